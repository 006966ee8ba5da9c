"""topomod.progress: a tqdm bar per stage on a terminal, plain lines otherwise, nothing when quiet.

A fake clock drives the line mode (no sleeping); a stream whose ``isatty()`` is True stands in for a terminal.
"""

from __future__ import annotations

import io

import pytest

from topomod import progress
from topomod.progress import Reporter


class FakeClock:
    """Monotonic seconds that advance by ``step`` at each call."""

    def __init__(self, step: float):
        self.now, self.step = 0.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_line_mode_prints_start_every_interval_and_done():
    stream = io.StringIO()
    r = Reporter(stream, interval=10.0, clock=FakeClock(4.0))  # 4 s per clock reading
    with r.stage("tolerance: Monte Carlo", 5, unit="chunks") as stage:
        for _ in range(5):
            stage.update()
    lines = stream.getvalue().splitlines()
    # clock readings: 4 at the start, 8, 12, 16, 20, 24 at the updates, 28 at the end; a line once 10 s have
    # passed since the last one (at 16: 12 s elapsed)
    assert lines == ["topomod: tolerance: Monte Carlo: started (5 chunks)",
                     "topomod: tolerance: Monte Carlo: 3/5 chunks, 12 s elapsed",
                     "topomod: tolerance: Monte Carlo: done, 5/5 chunks in 24.0 s"]


def test_line_mode_interval_is_the_module_constant_by_default(monkeypatch):
    assert progress.LINE_INTERVAL == 10.0
    monkeypatch.setattr(progress, "LINE_INTERVAL", 0.0)
    stream = io.StringIO()
    with Reporter(stream, clock=FakeClock(1.0)).stage("s", 3) as stage:
        for _ in range(3):
            stage.update()
    assert [line.split(": ", 2)[2] for line in stream.getvalue().splitlines()[1:4]] == [
        "1/3, 1 s elapsed", "2/3, 2 s elapsed", "3/3, 3 s elapsed"]


def test_notes_are_lines_and_a_cap_reports_the_count_reached():
    stream = io.StringIO()
    with Reporter(stream, clock=FakeClock(0.0)).stage("fit: emcee", 600, unit="steps", done=100, cap=True) as st:
        st.update(100)
        st.note("check: tau_max 12.3, ESS min 456, tentative")
    lines = stream.getvalue().splitlines()
    assert lines == ["topomod: fit: emcee: started (at most 600 steps)",
                     "topomod: fit: emcee: 200/600 steps: check: tau_max 12.3, ESS min 456, tentative",
                     "topomod: fit: emcee: done, 200 steps in 0.0 s"]


def test_terminal_mode_draws_a_labelled_tqdm_bar_with_eta_and_postfix():
    stream = Terminal()
    r = Reporter(stream, clock=FakeClock(1.0))
    assert r.terminal
    with r.stage("allocation: optimisation", 150, unit="evaluations", cap=True) as stage:
        stage.update(40)
        stage.note("check: converged")
    text = stream.getvalue()
    assert "allocation: optimisation" in text and "evaluations" in text
    assert "<" in text  # tqdm's elapsed<remaining: the ETA
    assert "check: converged" in text
    assert "40/40" in text  # a capped stage is completed at the count reached
    assert "topomod:" not in text  # no plain lines in a terminal


def test_quiet_and_silent_print_nothing():
    for stream in (io.StringIO(), Terminal()):
        r = Reporter(stream, quiet=True)
        with r.stage("x", 2) as stage:
            stage.update(2)
            stage.note("n")
        r.line("y")
        assert stream.getvalue() == "" and not r.terminal
    assert progress.reporter(None) is progress.SILENT and progress.SILENT.quiet


def test_no_end_line_when_a_stage_fails():
    stream = io.StringIO()
    with pytest.raises(RuntimeError):
        with Reporter(stream, clock=FakeClock(0.0)).stage("s", 2):
            raise RuntimeError("boom")
    assert stream.getvalue().splitlines() == ["topomod: s: started (2)"]
