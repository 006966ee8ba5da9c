"""topomod.locks: one writer per output (atomic creation, release on every exit, stale locks by PID).

The concurrent writer is a real second process that takes the lock and then waits on its stdin (a pipe): the test
goes on only after the holder has said so on its stdout, and the holder lets go only when the pipe is closed, so
no step depends on timing.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from topomod.locks import OutputLocked, lock_path, output_lock
from topomod.study.cli import main

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "study" / "seed.toml"

HOLDER = """
import sys
from topomod.locks import output_lock
with output_lock(sys.argv[1], command="test holder"):
    print("locked", flush=True)
    sys.stdin.read()  # until the test closes the pipe
"""


@pytest.fixture
def holder():
    """Start a process holding the lock of a target; yields (start(target) -> Popen)."""
    procs = []

    def start(target):
        proc = subprocess.Popen([sys.executable, "-c", HOLDER, str(target)], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, text=True)
        procs.append(proc)
        assert proc.stdout.readline().strip() == "locked"  # blocks until the lock is held
        return proc

    yield start
    for proc in procs:
        proc.stdin.close()
        proc.wait(timeout=60)


def dead_pid() -> int:
    """The PID of a process that has exited (and been reaped)."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_the_lock_file_sits_beside_the_target_and_holds_pid_and_host(tmp_path):
    target = tmp_path / "out"
    with output_lock(target, command="topomod fit") as path:
        assert path == tmp_path / ".out.lock" == lock_path(target)
        record = json.loads(path.read_text())
        assert record["pid"] == os.getpid() and record["host"] == socket.gethostname()
        assert record["command"] == "topomod fit" and not target.exists()  # the output itself is not touched
    assert not path.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_the_lock_is_released_on_an_exception_and_on_ctrl_c(tmp_path, exc):
    with pytest.raises(type(exc)):
        with output_lock(tmp_path / "out"):
            raise exc
    assert list(tmp_path.iterdir()) == []
    with output_lock(tmp_path / "out"):  # free again
        pass


def test_a_second_writer_is_refused_naming_the_output_and_the_holder(tmp_path):
    target = tmp_path / "out"
    with output_lock(target):
        with pytest.raises(OutputLocked) as info:
            with output_lock(target):
                pytest.fail("two writers hold one lock")
        message = str(info.value)
        assert message.startswith(f"{target} is being written by PID {os.getpid()} on {socket.gethostname()}")
        assert "\n" not in message
        assert lock_path(target).exists()  # the refused writer leaves the holder's lock alone
    assert not lock_path(target).exists()


def test_the_same_folder_by_another_path_is_the_same_lock(tmp_path, monkeypatch):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    monkeypatch.chdir(tmp_path / "real")
    (tmp_path / "out-link").symlink_to(tmp_path / "real" / "out")  # a link to the output itself (not there yet)
    with output_lock(tmp_path / "real" / "out"):
        for alias in (Path("out"), tmp_path / "link" / "out", tmp_path / "real" / "." / "out", tmp_path / "out-link",
                      tmp_path / "link" / ".." / "real" / "out"):
            with pytest.raises(OutputLocked):
                with output_lock(alias):
                    pass


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_note(tmp_path):
    path = lock_path(tmp_path / "out")
    pid = dead_pid()
    path.write_text(json.dumps({"pid": pid, "host": socket.gethostname(), "command": "topomod fit"}))
    notes = []
    with output_lock(tmp_path / "out", note=notes.append):
        assert json.loads(path.read_text())["pid"] == os.getpid()
    assert len(notes) == 1 and f"PID {pid}" in notes[0] and "no longer runs; taken over" in notes[0]
    assert list(tmp_path.iterdir()) == []


def test_a_stale_lock_note_is_one_stderr_line(tmp_path, capsys):
    lock_path(tmp_path / "out").write_text(json.dumps({"pid": dead_pid(), "host": socket.gethostname()}))
    with output_lock(tmp_path / "out"):
        pass
    err = capsys.readouterr().err
    assert err.startswith("topomod: note: ") and err.count("\n") == 1


def test_a_lock_of_another_host_or_unreadable_is_never_taken_over(tmp_path):
    path = lock_path(tmp_path / "out")
    path.write_text(json.dumps({"pid": dead_pid(), "host": "elsewhere.example"}))
    with pytest.raises(OutputLocked, match=f"on elsewhere.example.*another host: if that process is gone, remove "
                                           f"{path}"):
        with output_lock(tmp_path / "out"):
            pass
    path.write_text("")  # e.g. a writer killed between creating and filling its lock
    with pytest.raises(OutputLocked, match="cannot be read; if no topomod command writes there any more, remove"):
        with output_lock(tmp_path / "out"):
            pass
    assert path.exists()


def test_folders_made_for_the_lock_are_removed_with_it(tmp_path):
    with output_lock(tmp_path / "a" / "b" / "out"):
        assert (tmp_path / "a" / "b").is_dir()
    assert list(tmp_path.iterdir()) == []
    with output_lock(tmp_path / "a" / "b" / "out"):
        (tmp_path / "a" / "b" / "out").mkdir()  # the output was written: its folders stay
    assert (tmp_path / "a" / "b" / "out").is_dir() and not lock_path(tmp_path / "a" / "b" / "out").exists()


def test_a_lock_held_by_another_process_is_refused_and_freed_when_it_ends(tmp_path, holder):
    target = tmp_path / "out"
    proc = holder(target)
    with pytest.raises(OutputLocked, match=f"being written by PID {proc.pid} on .*test holder"):
        with output_lock(target):
            pass
    proc.stdin.close()
    assert proc.wait(timeout=60) == 0
    assert not lock_path(target).exists()
    with output_lock(target):
        pass


@pytest.mark.parametrize("command", [
    ["fit", str(SEED), "--steps", "100"],
    ["run", str(SEED), "--fast"],
    ["allocate", str(SEED)],
    ["simulate", str(SEED), "--kind", "profile", "--seed", "1"],
])
def test_a_second_concurrent_writer_exits_2_with_one_line(tmp_path, capsys, holder, command):
    """Every command that writes an --out refuses it while another process holds it, before any computing, and
    leaves the output as it was."""
    target = tmp_path / ("out.csv" if command[0] == "simulate" else "out.json" if command[0] == "allocate" else "out")
    proc = holder(target)
    status = main([*command, "--out", str(target)])
    out, err = capsys.readouterr()
    assert status == 2 and out == "", err
    assert err.strip().count("\n") == 0 and "Traceback" not in err
    assert err.startswith(f"topomod: error: {target} is being written by PID {proc.pid} on ")
    assert sorted(p.name for p in tmp_path.iterdir()) == [lock_path(target).name]  # nothing written but the lock


def test_run_locks_its_default_report_folder(tmp_path, capsys, holder, monkeypatch):
    """Without --out, run writes reports/<study>/<run_id>/ (relative to the working directory, here tmp_path):
    that folder is locked as an --out is."""
    import topomod.study.report.manifest as manifest

    monkeypatch.setattr(manifest, "run_id", lambda study, seed: "20261221T000000Z-fixed")
    monkeypatch.chdir(tmp_path)
    target = tmp_path / "reports" / "seed" / "20261221T000000Z-fixed"
    proc = holder(target)
    assert main(["run", str(SEED), "--fast"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("topomod: error: reports/seed/20261221T000000Z-fixed is being written by PID "
                          f"{proc.pid} "), err
    assert [p.name for p in target.parent.iterdir()] == [lock_path(target).name]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_an_output_in_a_read_only_folder_is_named_as_given(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(OSError) as info:
            with output_lock(folder / "out"):
                pass
    finally:
        folder.chmod(0o755)
    assert info.value.filename == str(folder / "out") and "creating its lock" in info.value.strerror


def test_a_lock_that_cannot_be_created_names_the_output(tmp_path, monkeypatch, capsys):
    """A failing creation (here ENOSPC from os.open) is an OSError naming the output the user gave: the CLI's
    one line 'topomod: error: <output>: No space left on device (creating its lock ...)', exit 2."""
    import errno

    real = os.open

    def full(path, flags, mode=0o777):
        if str(path).endswith(".lock"):
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, flags, mode)

    monkeypatch.setattr(os, "open", full)
    target = tmp_path / "out"
    assert main(["simulate", str(SEED), "--kind", "profile", "--seed", "1", "--out", str(target)]) == 2
    assert capsys.readouterr().err == (f"topomod: error: {target}: No space left on device (creating its lock "
                                       f"{lock_path(target)})\n")
    assert list(tmp_path.iterdir()) == []
