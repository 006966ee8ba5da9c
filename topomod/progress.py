"""Progress of long work on stderr: one labelled stage at a time, a bar in a terminal, plain lines otherwise.

A :class:`Reporter` is made once at the command-line edge and passed down as ``progress=`` to whatever runs
long (the tolerance study, the allocation, the fit, the report); a library function given ``progress=None``
is silent (:func:`reporter`).  Each piece of long work is a :meth:`Reporter.stage` with a label, a total and
a unit, used as a context manager and advanced with :meth:`Stage.update`:

- **stderr is a terminal**: a tqdm bar per stage, labelled, with done/total, rate and ETA; a stage's state
  (the emcee convergence checks) in the bar's postfix (:meth:`Stage.note`).
- **otherwise** (a log file, a pipe, CI): one line when a stage starts, one about every
  :data:`LINE_INTERVAL` seconds while it runs (stage, done/total, elapsed), one per :meth:`Stage.note`,
  and one when it ends.  Every line starts with ``topomod:``.
- **quiet** (``--quiet``): nothing at all.

Nothing is ever written to stdout (it carries ``--json``).  The clock and the line interval are
injectable, so tests need no sleeping.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
import time

__all__ = ["LINE_INTERVAL", "Reporter", "Stage", "SILENT", "reporter", "interrupts_kept"]

_interrupted = threading.Event()


@contextlib.contextmanager
def interrupts_kept():
    """Ctrl-C that a C callback cannot swallow.  While the block runs (in the main thread), SIGINT raises
    KeyboardInterrupt as Python's own handler does and is also remembered: every later :meth:`Stage.update`,
    :meth:`Stage.note` and stage start raises it again, and so does the end of the block.  (A KeyboardInterrupt
    raised inside a ctypes callback, e.g. numba's compiler through llvmlite, is printed as "Exception ignored"
    and dropped: the command carried on to exit 0.  While the block runs, ``sys.unraisablehook`` drops that
    KeyboardInterrupt silently, since it is remembered and raised again; other unraisable errors print as before.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        _interrupted.set()
        raise KeyboardInterrupt

    def unraisable(info):  # the KeyboardInterrupt a C callback dropped is remembered: no "Exception ignored" block
        if not isinstance(info.exc_value, KeyboardInterrupt):
            previous_hook(info)

    _interrupted.clear()
    previous, previous_hook = signal.signal(signal.SIGINT, handler), sys.unraisablehook
    sys.unraisablehook = unraisable
    try:
        yield
        _raise_if_interrupted()
    finally:
        signal.signal(signal.SIGINT, previous)
        sys.unraisablehook = previous_hook
        _interrupted.clear()


def _raise_if_interrupted() -> None:
    if _interrupted.is_set():
        raise KeyboardInterrupt

#: Seconds between two progress lines of a running stage when stderr is not a terminal.
LINE_INTERVAL = 10.0


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


class Reporter:
    """Where and how stages report: ``stream`` (default ``sys.stderr`` when made), terminal or lines.

    Parameters
    ----------
    stream : text stream, optional
        Default ``sys.stderr`` at construction.  A terminal (``isatty()``) gets tqdm bars, anything else lines.
    quiet : bool
        Report nothing.
    interval : float, optional
        Seconds between the lines of a running stage [s]; default :data:`LINE_INTERVAL` (read when made).
    clock : callable
        Monotonic seconds (``time.monotonic``); tests pass a fake one.
    """

    def __init__(self, stream=None, *, quiet: bool = False, interval: float | None = None, clock=time.monotonic):
        self.stream = sys.stderr if stream is None else stream
        self.quiet = bool(quiet)
        self.interval = LINE_INTERVAL if interval is None else float(interval)
        self.clock = clock
        self.terminal = not self.quiet and _isatty(self.stream)

    def stage(self, label: str, total: int | None = None, *, unit: str = "", done: int = 0,
              cap: bool = False) -> "Stage":
        """A stage of ``total`` ``unit`` (None: unknown), ``done`` of them already (a resumed chain).

        ``cap``: ``total`` is an upper bound (a step cap, an evaluation budget) that the work may stop short of;
        the bar is then completed at the count reached.
        """
        return Stage(self, label, total, unit, done, cap)

    def line(self, text: str) -> None:
        """One line ``topomod: text`` (not in quiet mode)."""
        if not self.quiet:
            print(f"topomod: {text}", file=self.stream, flush=True)


class Stage:
    """One labelled stage of a :class:`Reporter`; use ``with reporter.stage(...) as stage:``."""

    def __init__(self, reporter: Reporter, label: str, total, unit: str, done: int, cap: bool):
        self.reporter, self.label, self.total, self.unit = reporter, label, total, unit
        self.done, self.cap = int(done), cap
        self._bar = None
        self._start = self._last = None

    def _count(self, of_total: bool = True) -> str:
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.done}/{self.total}{unit}" if self.total is not None and of_total else f"{self.done}{unit}"

    def __enter__(self):
        _raise_if_interrupted()
        r = self.reporter
        self._start = self._last = r.clock()
        if r.quiet:
            return self
        if r.terminal:
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, initial=self.done, desc=self.label, unit=self.unit or "it",
                             file=r.stream, dynamic_ncols=True, leave=True)
        else:
            unit = f" {self.unit}" if self.unit else ""
            total = "" if self.total is None else f" ({'at most ' if self.cap else ''}{self.total}{unit})"
            r.line(f"{self.label}: started{total}")
        return self

    def update(self, n: int = 1) -> None:
        """``n`` more done; in line mode a line when :attr:`Reporter.interval` has passed since the last."""
        _raise_if_interrupted()
        self.done += int(n)
        r = self.reporter
        if r.quiet:
            return
        if self._bar is not None:
            self._bar.update(int(n))
            return
        now = r.clock()
        if now - self._last >= r.interval:
            self._last = now
            r.line(f"{self.label}: {self._count()}, {now - self._start:.0f} s elapsed")

    def note(self, text: str) -> None:
        """The stage's state so far (e.g. a convergence check): the bar's postfix, or one line."""
        _raise_if_interrupted()
        r = self.reporter
        if r.quiet:
            return
        if self._bar is not None:
            self._bar.set_postfix_str(text)
        else:
            self._last = r.clock()
            r.line(f"{self.label}: {self._count()}: {text}")

    def __exit__(self, exc_type, exc, tb) -> None:
        r = self.reporter
        if r.quiet:
            return
        if self._bar is not None:
            if self.cap and exc_type is None:
                self._bar.total = self._bar.n
                self._bar.refresh()
            self._bar.close()
        elif exc_type is None:
            count = f"{self._count(of_total=not self.cap)} " if self.total is not None or self.done else ""
            r.line(f"{self.label}: done, {count}in {r.clock() - self._start:.1f} s")


#: A reporter that reports nothing (the default of every library function).
SILENT = Reporter(quiet=True)


def reporter(progress: Reporter | None) -> Reporter:
    """``progress``, or :data:`SILENT` for None."""
    return SILENT if progress is None else progress
