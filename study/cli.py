"""The ``topomod`` command line: evaluate, run, tolerance, allocate, simulate, fit.

``main(argv=None) -> int`` so that tests call it in process.  Exit status: 0
success, 2 bad input (one line on stderr, no traceback, nothing written), 3 an
allocation that is infeasible or fails its fresh verification (the best
allocation found is still written, marked), 1 a closed output pipe.  Every command
that writes an output (fit, run, allocate --out, simulate) holds its lock
(:func:`topomod.locks.output_lock`) from its first check to its last write: a
second writer of the same output gets status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import io
import math
import os
import sys
from pathlib import Path

from topomod.files import to_json
from topomod.locks import output_lock, remove_orphans
from topomod.model.errors import ModelInputError
from topomod.progress import Reporter, interrupts_kept
from topomod.study.report.text import (format_allocation, format_binding, format_evaluate, format_fit,
                                       format_simulated, format_tolerance)
from topomod.study.tolerance.executors import SCHEDULER_TIMEOUT
from topomod.study.tolerance.limits import check_design_limits

__all__ = ["main", "COMMANDS", "EXIT_STATUS"]

EXIT_OK, EXIT_PIPE, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 4, 130
#: Every exit status of every command, as the README's table gives them (tests/study/test_cli.py checks it).
EXIT_STATUS = {EXIT_OK: "success", EXIT_PIPE: "the reader of the output closed the pipe",
               EXIT_BAD_INPUT: "bad input, or a file that cannot be read or written",
               EXIT_INFEASIBLE: "allocate: infeasible, or its fresh verification failed",
               EXIT_INTERNAL: "internal error (a bug): one line, the traceback in a log file or with --debug",
               EXIT_INTERRUPTED: "interrupted (Ctrl-C)"}


class _Parser(argparse.ArgumentParser):
    """argparse that reports through our error path (status 2, one line)."""

    def error(self, message):
        raise ModelInputError(message if self.prog == "topomod" else f"{self.prog}: {message}")


def _add_study(parser, set_option=True):
    parser.add_argument("study", type=Path, help="study file (TOML)")
    if set_option:
        parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                            help="override a study key, e.g. options.clearance_model=paper (repeatable)")


def cmd_evaluate(args) -> int:
    from topomod.study.studyfile.schema import load_study

    study = load_study(args.study, args.overrides)  # a bad study is refused before the model imports (~1 s)
    from topomod.study.nominal.records import evaluate_study, summary

    phase_deg = args.phase_deg % 360.0  # modulo one crank turn, after which every pin is back where it was
    phase_deg = 0.0 if phase_deg == 360.0 else phase_deg  # (-1e-20) % 360.0 rounds to 360.0
    record = summary(study, evaluate_study(study, phase=math.radians(phase_deg)), phase_deg=phase_deg)
    if args.json:
        args.stdout.write(to_json(record))
    else:
        print(format_evaluate(record))
    return EXIT_OK


def _as_ground(study, args):
    """The study with ``--modification-from FIT.json``: its tolerance model draws the as-ground modification from
    the fit's posterior (checked now, before any computing)."""
    if args.modification_from is None:
        return study
    from topomod.study.studyfile.asground import with_as_ground

    return with_as_ground(study, args.modification_from, where=f"--modification-from {args.modification_from}")


def cmd_run(args) -> int:
    from topomod.study.studyfile.schema import load_study

    study = load_study(args.study, args.overrides)  # refused before the Monte Carlo imports (scipy.stats: ~1.5 s)
    study = _as_ground(study, args)
    from topomod.study.report import manifest as mf

    seed = study.monte_carlo.seed if args.seed is None else args.seed
    run = mf.run_id(study, seed)
    out = args.out if args.out is not None else Path("reports") / study.name / run
    _check_output(out, "--out" if args.out is not None else "the report folder", folder=True, empty=True)
    check_design_limits(study, qmc=True, sobol=True, command="run")
    with output_lock(out, command="topomod run"):  # one writer per report folder
        _check_output(out, "--out" if args.out is not None else "the report folder", folder=True, empty=True)
        remove_orphans(out.parent, kind="folder")  # report folders of killed runs (none is written without a lock)
        from topomod.study.report.render import write_report  # matplotlib: imported once the inputs are checked
        from topomod.study.run import build_records
        from topomod.study.tolerance.executors import make_executor

        with make_executor(args.workers, args.scheduler, args.scheduler_timeout) as executor:
            records = build_records(study, fast=args.fast, seed=seed, executor=executor, progress=args.progress)
        manifest = mf.build_manifest(study, seed=seed, command=mf.command_line(args.argv), run=run, fast=args.fast)
        try:
            path = write_report(records, out, manifest, progress=args.progress)
        except OSError as exc:  # the report is written in a temporary folder: name the folder the user gave
            raise OSError(exc.errno, f"{exc.strerror or exc} (writing the report; nothing was left)", str(out)) \
                from exc
    print(f"report: {path / 'index.html'}")
    print(f"        {path / 'report.md'}")
    return EXIT_OK


def _with_tolerances(args):
    from topomod.study.studyfile.schema import load_study

    study = load_study(args.study, args.overrides)
    if getattr(args, "modification_from", None) is not None:
        study = _as_ground(study, args)
    if study.tolerances is None:
        raise ModelInputError(f"{args.study} has no [tolerances] tables; a tolerance study needs at least one "
                              f"(or --modification-from FIT.json)")
    return study


def cmd_tolerance(args) -> int:
    if args.discs is not None:  # the study key, validated there (one line, exit 2)
        args.overrides = [*args.overrides, f"monte_carlo.discs={args.discs}"]
    study = _with_tolerances(args)  # a bad study is refused before the Monte Carlo imports (scipy.stats: ~1.5 s)
    mc = study.monte_carlo
    check_design_limits(study, qmc=args.qmc or mc.method == "qmc", sobol=not args.no_sobol, command="tolerance")
    from topomod.study.tolerance.executors import make_executor
    from topomod.study.tolerance.propagation import run_tolerance

    with make_executor(args.workers, args.scheduler, args.scheduler_timeout) as executor:
        result = run_tolerance(study, samples=args.samples or mc.samples, method="qmc" if args.qmc else mc.method,
                               phases=args.phases or mc.phases, seed=mc.seed if args.seed is None else args.seed,
                               executor=executor, stop_halfwidth=args.stop_halfwidth or mc.stop_halfwidth,
                               sobol_samples=args.sobol_samples or mc.sobol_samples, sobol=not args.no_sobol,
                               progress=args.progress)
    if args.json:
        args.stdout.write(to_json(result.summary))
    else:
        print(format_tolerance(result.summary))
    return EXIT_OK


def cmd_allocate(args) -> int:
    study = _with_tolerances(args)  # a bad study is refused before the Monte Carlo imports (scipy.stats: ~1.5 s)
    if not study.requirements:
        raise ModelInputError(f"{args.study} has no [requirements]; the allocation needs at least one")
    if not study.tolerances.tolerances:
        raise ModelInputError(f"{args.study}: the allocation needs [tolerances] tables to allocate widths to; the "
                              f"as-ground modification of the fit alone has none")
    seed = study.monte_carlo.seed if args.seed is None else args.seed
    check_design_limits(study, qmc=True, sobol=False, command="allocate")
    if args.out is not None:
        _check_output(args.out, "--out", folder=False, empty=True)
    from topomod.study.report import manifest as mf
    from topomod.study.tolerance.allocation import allocate
    from topomod.study.tolerance.executors import make_executor

    lock = contextlib.nullcontext() if args.out is None else output_lock(args.out, command="topomod allocate")
    with lock:  # one writer per --out file, from the start of the computing to the write
        if args.out is not None:
            _check_output(args.out, "--out", folder=False, empty=True)  # again: another run may have just written it
            remove_orphans(args.out.parent, kind="file", target=args.out.name)
        with make_executor(args.workers, args.scheduler, args.scheduler_timeout) as executor:
            result = allocate(study, seed=seed, executor=executor, progress=args.progress)
        record = result.to_dict()
        text = mf.dumps(record)
        if args.out is not None:
            mf.write_text_atomic(args.out, text)
    requirements = {r.output: {"sense": r.sense, "limit": r.limit} for r in study.requirements}
    if args.json:
        args.stdout.write(text)
    else:
        print(format_allocation(record, requirements))
    if not result.feasible:
        print(f"topomod: the allocation is infeasible: {format_binding(record, requirements)}; the best allocation "
              f"found is marked infeasible", file=sys.stderr)
        return EXIT_INFEASIBLE
    if not result.passed:
        print("topomod: the allocation met its smoothed constraints but the fresh verification run misses a "
              "target; it is written with passed = false", file=sys.stderr)
        return EXIT_INFEASIBLE
    return EXIT_OK


def cmd_simulate(args) -> int:
    from topomod.study.studyfile.schema import load_study

    study = load_study(args.study, args.overrides)
    _check_output(args.out, "--out", folder=False, empty=True)
    options = {}
    if args.noise is not None:
        if not 0.0 <= args.noise < math.inf:
            raise ModelInputError(f"--noise {args.noise} must be a finite noise sd >= 0 "
                                  f"({'um' if args.kind == 'profile' else 'arcsec'})")
        options["noise_um" if args.kind == "profile" else "noise_arcsec"] = args.noise
    if args.outliers is not None:
        if args.kind != "profile" or not 0 <= args.outliers < 0.5:
            raise ModelInputError(f"--outliers {args.outliers} is for --kind profile only, with 0 <= fraction < 0.5")
        options["outlier_fraction"] = args.outliers
    from topomod.inference.io import write_lost_motion_csv, write_profile_csv  # the model: once the input is checked
    from topomod.inference.simulate import simulate_lost_motion, simulate_profile
    from topomod.study.identification import design_of
    from topomod.study.report import manifest as mf

    with output_lock(args.out, command="topomod simulate"):  # one writer per --out, from before the simulation
        _check_output(args.out, "--out", folder=False, empty=True)  # again: another run may have just written it
        remove_orphans(args.out.parent, kind="file", target=args.out.name)
        if args.kind == "profile":
            data, meta = simulate_profile(design_of(study), seed=args.seed, name=study.name, **options)
        else:
            data, meta = simulate_lost_motion(design_of(study), seed=args.seed, name=study.name, **options)
        meta = {k: (v if isinstance(v, str) else json.dumps(v)) for k, v in meta.items()}
        meta["command"] = " ".join(mf.command_line(args.argv))
        meta["code"] = json.dumps(mf.git_commit())
        (write_profile_csv if args.kind == "profile" else write_lost_motion_csv)(args.out, data, meta)
    print(format_simulated(args.out))
    return EXIT_OK


def cmd_fit(args) -> int:
    from topomod.study.studyfile.schema import load_study

    study = load_study(args.study, args.overrides)
    paths = args.data or list(study.inference.data)
    if not paths:
        raise ModelInputError("fit needs --data FILE.csv (or [inference.data] files = [...] in the study)")
    for path in args.data:  # the files of the study are checked when it is loaded
        _check_input(path, "--data")
    out = args.out if args.out is not None else Path("reports") / study.name / "fit"
    option = "--out" if args.out is not None else "the fit folder"
    chain = out / "chain.h5"
    _check_fit_output(out, option, chain, args.resume)
    from topomod.study.identification import fit_study  # emcee, h5py and the model: once the inputs are checked
    from topomod.study.report import manifest as mf

    with output_lock(out, command="topomod fit"):  # one writer per chain: checked, sampled and recorded under it
        _check_fit_output(out, option, chain, args.resume)  # again, under the lock
        created = not out.exists()
        remove_orphans(out, kind="file")  # the temporary checkpoints of a killed fit (ours: we hold the lock)
        try:
            outcome = fit_study(study, paths, kind=args.kind, walkers=args.walkers, steps=args.steps,
                                seed=args.seed, out_dir=out, resume=args.resume, progress=args.progress)
            mf.write_text_atomic(out / "fit.json", mf.dumps(outcome.record))
        except BaseException:
            if created:  # a fit that wrote no checkpoint leaves no folder (one that did keeps it, for --resume)
                with contextlib.suppress(OSError):
                    out.rmdir()
            raise
    if args.json:
        args.stdout.write(to_json(outcome.record))
        return EXIT_OK
    print(format_fit(outcome.record, out / "fit.json"))
    return EXIT_OK


def _check_input(path: Path, option: str) -> None:
    """A file named on the command line is there and readable, checked before any computing."""
    if not path.is_file():
        what = "a folder" if path.is_dir() else "not there"
        raise ModelInputError(f"{option} {path} is {what}; a readable data file (CSV) is needed")
    if not os.access(path, os.R_OK):
        raise ModelInputError(f"{option} {path} cannot be read (no permission)")


def _check_fit_output(out: Path, option: str, chain: Path, resume: bool) -> None:
    """The fit folder can be written and holds no chain, unless the fit resumes it."""
    _check_output(out, option, folder=True)
    if chain.exists() and not resume:
        raise ModelInputError(f"{chain} holds a previous chain; use --resume to continue it or choose --out")


def _check_output(path: Path, option: str, *, folder: bool, empty: bool = False) -> None:
    """The output ``path`` can be written, checked before any computing: a folder (``folder``) must not be a
    file (``empty``: nor a folder with something in it), a file must not be a folder (``empty``: must not exist, a
    previous result is never overwritten); the nearest existing folder above it must be a folder that this user may
    write in.  One line naming ``option`` and ``path``."""
    need = "a folder" if folder else "a file"
    if path.is_symlink() and not path.exists():
        raise ModelInputError(f"{option} {path} is a broken symbolic link; {need} is needed")
    if path.exists():
        if folder and not path.is_dir():
            raise ModelInputError(f"{option} {path} exists and is not a folder; choose a new folder")
        if folder and empty and any(path.iterdir()):
            raise ModelInputError(f"{option} {path} exists and is not empty; choose a new folder")
        if not folder and path.is_dir():
            raise ModelInputError(f"{option} {path} is a folder; a file name is needed")
        if not folder and not path.is_file():
            raise ModelInputError(f"{option} {path} exists and is not a regular file; choose a file name")
        if not folder and empty:
            raise ModelInputError(f"{option} {path} exists (a previous result, never overwritten); choose a new file "
                                  f"name or remove it")
    parent = path.absolute().parent
    while not parent.exists() and not parent.is_symlink() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise ModelInputError(f"{option} {path}: {parent} is not a folder, so {path} cannot be created")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ModelInputError(f"{option} {path}: no permission to write in {parent}")


def _integer(minimum: int, what: str):
    """argparse type: an integer >= ``minimum``; the error names ``what``."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < minimum:
            raise argparse.ArgumentTypeError(f"{text!r} must be {what}")
        return value
    return parse


_seed = _integer(0, "a non-negative integer (--seed)")
_positive = _integer(1, "a positive integer")


def _finite(option: str):
    """argparse type: a finite number; the error names ``option``."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{option} {text!r} must be a finite number")
        return value
    return parse


def _study_size(option: str, path: str, name: str):
    """argparse type: an integer that the study key ``[path] name`` admits (one source of the range: the schema)."""
    def parse(text: str) -> int:
        from topomod.study.studyfile.schema import SCHEMA, check_value

        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} {text!r} must be an integer, "
                                             f"{SCHEMA[path].key(name).describe()}") from None
        try:
            return check_value(option, path, name, value)
        except ModelInputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return parse


def _setup_evaluate(p):
    _add_study(p)
    p.add_argument("--phase-deg", type=_finite("--phase-deg"), default=0.0, metavar="PSI",
                   help="crank phase psi [deg], any finite number, taken modulo 360 (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _setup_run(p):
    _add_study(p)
    p.add_argument("--out", type=Path, default=None, help="output folder (default reports/<study>/<run_id>/)")
    p.add_argument("--seed", type=_seed, default=None,
                   help="random seed of the tolerance study (default [monte_carlo] seed), in the manifest")
    p.add_argument("--fast", action="store_true", help="coarser curves, fewer crank phases and samples (CI)")
    _add_modification_from(p)
    _add_executor(p)


def _add_modification_from(p):
    p.add_argument("--modification-from", type=Path, default=None, metavar="FIT.json",
                   help="draw the as-ground rotation, clearances and exponent jointly from this fit's posterior "
                        "(the fit.json of `topomod fit`, status converged; replaces [monte_carlo] modification_from)")


def _open_interval(option: str, high: float, what: str):
    """argparse type: a number in (0, ``high``); the error names ``option`` and says ``what`` is allowed."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not 0 < value < high:
            raise argparse.ArgumentTypeError(f"{option} {text!r} must be {what}")
        return value
    return parse


_halfwidth = _open_interval("--stop-halfwidth", 0.5, "a number in (0, 0.5)")
_seconds = _open_interval("--scheduler-timeout", math.inf, "a number of seconds > 0")


def _add_executor(p):
    p.add_argument("--workers", type=_positive, default=None, help="local worker processes (default: in process)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler address (tcp://host:port)")
    p.add_argument("--scheduler-timeout", type=_seconds, default=SCHEDULER_TIMEOUT, metavar="SECONDS",
                   help=f"how long to wait for the Dask scheduler (default {SCHEDULER_TIMEOUT:g} s)")


def _setup_scale_out(p):
    p.add_argument("--seed", type=_seed, default=None, help="random seed (default [monte_carlo] seed)")
    _add_executor(p)


def _setup_tolerance(p):
    _add_study(p)
    p.add_argument("--samples", type=_study_size("--samples", "monte_carlo", "samples"), default=None,
                   help="samples of the errors (default [monte_carlo]; with --qmc rounded up to a power of two)")
    p.add_argument("--qmc", action="store_true", help="scrambled Sobol points instead of plain Monte Carlo")
    p.add_argument("--phases", type=_study_size("--phases", "monte_carlo", "phases"), default=None,
                   help="crank phases per sample, 1..1024 (default [monte_carlo])")
    p.add_argument("--sobol-samples", type=_study_size("--sobol-samples", "monte_carlo", "sobol_samples"),
                   default=None, help="rows of the Sobol-index design, a power of two >= 16")
    p.add_argument("--no-sobol", action="store_true", help="skip the Sobol indices")
    p.add_argument("--discs", default=None, metavar="1|2",
                   help="discs per sample: 1 at [load] disc_share, 2 the two-disc unit (default [monte_carlo] discs)")
    p.add_argument("--stop-halfwidth", type=_halfwidth, default=None,
                   help="stop once the 95 %% interval of P(any violation) is narrower than +-H")
    _add_modification_from(p)
    _setup_scale_out(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _setup_allocate(p):
    _add_study(p)
    _add_modification_from(p)
    _setup_scale_out(p)
    p.add_argument("--out", type=Path, default=None, help="also write the allocation JSON to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _setup_simulate(p):
    _add_study(p)
    p.add_argument("--kind", required=True, choices=("profile", "lost-motion"), help="what to simulate")
    p.add_argument("--seed", type=_seed, required=True, help="random seed of the noise and outliers")
    p.add_argument("--out", type=Path, required=True, help="CSV file to write")
    p.add_argument("--noise", type=float, default=None,
                   help="noise sd: um for profiles (default 0.5), arcsec for lost motion (default 1.0)")
    p.add_argument("--outliers", type=float, default=None,
                   help="profile only: fraction of points moved by +-5 um (default 0)")


def _setup_fit(p):
    _add_study(p)
    p.add_argument("--data", action="append", type=Path, default=[], help="data file (repeatable)")
    p.add_argument("--kind", choices=("profile", "lost-motion"), default=None, help="confirm the kind of the data")
    p.add_argument("--out", type=Path, default=None, help="folder of the chain and fit.json (reports/<study>/fit)")
    p.add_argument("--walkers", type=_study_size("--walkers", "inference", "walkers"), default=None,
                   help="emcee walkers (default [inference])")
    p.add_argument("--steps", type=_study_size("--steps", "inference", "steps"), default=None,
                   help="step cap (default [inference])")
    p.add_argument("--seed", type=_seed, default=None, help="random seed (default [inference] seed)")
    p.add_argument("--resume", action="store_true", help="continue the chain in --out to the requested length")
    p.add_argument("--json", action="store_true", help="print one JSON object")


#: Subcommands: name -> (help, argument setup, handler).
COMMANDS = {
    "evaluate": ("evaluate the nominal design at a crank phase (default 0)", _setup_evaluate, cmd_evaluate),
    "run": ("run the study and write the report", _setup_run, cmd_run),
    "tolerance": ("propagate the tolerances by Monte Carlo: distributions, violations, Sobol indices",
                  _setup_tolerance, cmd_tolerance),
    "allocate": ("allocate tolerance widths at the lowest cost (nlopt COBYLA), verified by a fresh run",
                 _setup_allocate, cmd_allocate),
    "simulate": ("simulate profile traces or a lost-motion test from the study's design", _setup_simulate,
                 cmd_simulate),
    "fit": ("identify the as-ground modification from data (nlopt MAP start, emcee)", _setup_fit, cmd_fit),
}


def build_parser() -> argparse.ArgumentParser:
    import topomod

    parser = _Parser(prog="topomod", description="Topologically modified cycloid-pin stage of RV reducers.")
    parser.add_argument("--version", action="version", version=f"topomod {topomod.__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="print the traceback of an internal error (anywhere on the command line)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, (text, setup, handler) in COMMANDS.items():
        p = sub.add_parser(name, help=text, description=text)
        setup(p)
        p.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr (errors are still printed)")
        p.set_defaults(handler=handler)
    return parser


def _internal_error(exc: BaseException, debug: bool) -> int:
    """One line for an unexpected exception; its traceback on stderr with --debug, else in a log file the line names."""
    import tempfile
    import traceback

    text = "".join(traceback.format_exception(exc))
    where = "printed above"
    if debug:
        print(text, file=sys.stderr, end="")
    else:
        try:
            fd, log = tempfile.mkstemp(prefix="topomod-internal-error-", suffix=".log")
            with open(fd, "w", encoding="utf-8") as fh:
                fh.write(text)
            where = f"in {log}"
        except OSError:
            where = "not saved (rerun with --debug)"
    print(f"topomod: internal error: {type(exc).__name__}: {exc} (a bug; traceback {where})", file=sys.stderr)
    return EXIT_INTERNAL


@contextlib.contextmanager
def _library_output_to_stderr():
    """While a ``--json`` command runs, whatever is printed to stdout goes to stderr: Python's ``sys.stdout``
    (emcee prints its error block there, a warning or progress of a library) and, when stdout is a file
    descriptor of its own, descriptor 1 itself (what a compiled library, nlopt or numba, writes from C).  stdout
    then holds the one JSON object alone."""
    sys.stdout.flush()
    saved = None
    try:
        if os.path.sameopenfile(1, 2):
            raise OSError("stdout is stderr")  # nothing to separate
        saved = os.dup(1)
        os.dup2(2, 1)
    except (OSError, ValueError):
        saved = None
    real, sys.stdout = sys.stdout, sys.stderr
    try:
        yield
    finally:
        sys.stdout = real
        if saved is not None:
            _flush_c_stdout()
            os.dup2(saved, 1)
            os.close(saved)


def _flush_c_stdout() -> None:
    """Flush the C library's stdout buffer (a compiled library's printf), so that it goes where fd 1 points now."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):  # pragma: no cover - no C library to ask (Windows)
        pass


def _forget_unhandled_interrupt() -> None:
    """Undo CPython's record of a KeyboardInterrupt that left an ``exec`` of a string, once main has handled it.

    CPython (3.11 and later, Python/pythonrun.c ``run_eval_code_obj``) sets a process-wide flag when a
    KeyboardInterrupt propagates out of code evaluated from a string, which ``exec(str)`` does (dataclasses and
    numba build functions that way, and imports run inside them); at exit an interpreter started with ``-m``
    (``python -m topomod``) then kills itself by SIGINT, status -2, whatever main returned, although main caught
    the interrupt and printed its line.  A Ctrl-C that lands inside such an ``exec`` did that in 3 of 20 runs of
    ``python -m topomod fit`` (the flake of tests/study/test_cli_faults.py's Ctrl-C-during-fit test;
    test_ctrl_c_inside_an_exec_of_a_string_is_still_130 makes it deterministic).  The same function clears the flag
    when it starts an evaluation, so evaluating an empty string clears it.
    """
    exec("")  # noqa: S102 - an empty string: only its side effect on the flag


def main(argv=None) -> int:
    """Entry point of ``topomod``; returns the exit status (EXIT_STATUS), one line on stderr for each failure."""
    argv = sys.argv[1:] if argv is None else list(argv)
    debug = "--debug" in argv  # anywhere on the line, before or after the command
    try:
        args = build_parser().parse_args([a for a in argv if a != "--debug"])
        args.argv = argv
        args.progress = Reporter(sys.stderr, quiet=args.quiet)
        if not getattr(args, "json", False):
            args.stdout = sys.stdout
            with interrupts_kept():  # Ctrl-C is 130 even when it lands in a C callback (numba's compiler)
                return args.handler(args)
        args.stdout = io.StringIO()  # the one JSON object, printed once the command has succeeded
        with _library_output_to_stderr(), interrupts_kept():
            status = args.handler(args)
        sys.stdout.write(args.stdout.getvalue())
        sys.stdout.flush()
        return status
    except ModelInputError as exc:
        print(f"topomod: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # the reader (e.g. `head`) closed the pipe: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_PIPE
    except KeyboardInterrupt:
        print("topomod: interrupted (Ctrl-C)", file=sys.stderr)
        _forget_unhandled_interrupt()
        return EXIT_INTERRUPTED
    except ImportError as exc:  # an optional dependency (dask) is missing
        print(f"topomod: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # a file that cannot be read or written: the disk is full, no permission, ...
        name = exc.filename if exc.filename is not None else ""
        what = exc.strerror or str(exc)
        print(f"topomod: error: {name}{': ' if name else ''}{what}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - the contract: every exception class has its status (MemoryError too)
        return _internal_error(exc, debug)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
