"""One writer per output: an exclusive lock file beside every output folder or file a command writes.

``with output_lock(target):`` holds ``<parent>/.<name>.lock`` beside ``target`` (the ``--out`` folder of
``fit`` and ``run``, the ``--out`` file of ``allocate`` and ``simulate``).  The lock file is created with
``O_CREAT | O_EXCL`` (atomic: of two writers exactly one creates it) and holds the PID, the host, the command
and a random token; it is removed when the block ends, also on an exception or Ctrl-C, and only while it still
holds this writer's token.  A second writer gets :class:`OutputLocked` (a ``ModelInputError``: exit status 2,
one line naming the output and the holder's PID).  A lock left by a process that died without clean-up
(SIGKILL, power loss) is *stale* when its host is this host and its PID no longer runs: it is taken over with
one note on stderr.  A lock from another host, or one that cannot be read, is never taken over (its PID
cannot be checked from here): the message names the lock file to remove by hand.

The lock sits beside the target, not inside it, so that one rule serves folders and files: ``run`` creates its
report folder by renaming a finished temporary folder (which needs the target absent or empty), and a
refused ``fit`` creates no output folder.  Folders created only to hold the lock are removed again with it.

A writer killed without clean-up also leaves its temporary file or folder (``.<name>.<8 characters>.tmp``);
:func:`remove_orphans`, called by the next writer under its lock, removes those whose target no live writer holds.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import re
import socket
import sys
import uuid
from pathlib import Path

from topomod.model.errors import ModelInputError

__all__ = ["OutputLocked", "output_lock", "lock_path", "remove_orphans"]


class OutputLocked(ModelInputError):
    """Another writer holds the lock of an output (folder or file)."""


def lock_path(target) -> Path:
    """The lock file of ``target``: ``.<name>.lock`` in the folder that holds it, symlinks resolved (so that every
    path to one output, relative, absolute or through a link, names one lock)."""
    target = Path(target).resolve()
    return target.parent / f".{target.name}.lock"


def _alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host (one owned by another user counts as running)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:  # e.g. Windows: no signal 0 for a foreign process; assume it runs (never steal a live lock)
        return True
    return True


def _read(path: Path) -> dict | None:
    """The holder recorded in a lock file; None when the file is gone; {} when it cannot be read or parsed."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except OSError:
        return {}
    try:
        holder = json.loads(text)
    except ValueError:
        return {}
    return holder if isinstance(holder, dict) and isinstance(holder.get("pid"), int) else {}


def _create(path: Path, record: dict) -> bool:
    """Create the lock file holding ``record``; False when it exists already."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(json.dumps(record) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return True


def _take_over(path: Path, stale: dict) -> bool:
    """Remove the stale lock ``stale`` at ``path`` unless another writer replaced it meanwhile.

    The file is first renamed to a name of this process's own (atomic: of two writers taking over at once one
    gets the file, the other a FileNotFoundError); if what was moved aside is not the stale lock (a third writer
    created a fresh one in between), it is linked back."""
    aside = path.with_name(f"{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.stale")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return True  # another writer removed it first; try to create ours
    if _read(aside) == stale:
        aside.unlink(missing_ok=True)
        return True
    try:
        os.link(aside, path)  # not ours to remove: put it back (fails if yet another lock exists: keep that one)
    except OSError:
        pass
    aside.unlink(missing_ok=True)
    return False


def _describe(holder: dict) -> str:
    command = f", {holder['command']}" if holder.get("command") else ""
    since = f", since {holder['started']}" if holder.get("started") else ""
    return f"PID {holder['pid']} on {holder.get('host', '?')}{command}{since}"


def _created_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; the ones created, innermost first."""
    missing = []
    while not folder.exists():
        missing.append(folder)
        folder = folder.parent
    for path in reversed(missing):
        with contextlib.suppress(FileExistsError):
            path.mkdir()
    return missing


@contextlib.contextmanager
def output_lock(target, *, command: str = "topomod", note=None):
    """Hold the exclusive lock of the output ``target`` (a folder or a file) for the ``with`` block.

    Parameters
    ----------
    target : str or Path
        The output as the user gave it; messages name it as given.
    command : str
        What holds the lock (recorded in the lock file and named to a second writer), e.g. ``"topomod fit"``.
    note : callable, optional
        Called with one line when a stale lock is taken over; default: print ``topomod: note: ...`` on stderr.

    Raises
    ------
    OutputLocked
        Another live writer holds the lock, or the lock file cannot be read or belongs to another host.
    """
    target = Path(target)
    path = lock_path(target)
    try:
        created = _created_parents(path.parent)
    except OSError as exc:  # named by the output the user gave, not by the lock file
        raise OSError(exc.errno, f"{exc.strerror} (creating the folder of its lock, {exc.filename})",
                      str(target)) from None
    record = {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
              "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
              "token": uuid.uuid4().hex}
    try:
        for _ in range(10):  # each round: create, or take over a stale lock, or refuse
            try:
                if _create(path, record):
                    break
            except OSError as exc:  # no permission, a full disk: named by the output the user gave
                raise OSError(exc.errno, f"{exc.strerror} (creating its lock {path})", str(target)) from None
            holder = _read(path)
            if holder is None:
                continue  # released between our attempt and the read
            if not holder:
                raise OutputLocked(f"{target} is locked by {path}, which cannot be read; if no topomod command "
                                   f"writes there any more, remove that file")
            mine = holder.get("host") == record["host"]
            if not mine or _alive(holder["pid"]):
                hint = "" if mine else (f" (another host: if that process is gone, remove {path})")
                raise OutputLocked(f"{target} is being written by {_describe(holder)}{hint}; one writer per "
                                   f"output: wait for it or choose another --out")
            if _take_over(path, holder):
                (note or _print_note)(f"{path} was left by {_describe(holder)}, which no longer runs; taken over")
        else:  # pragma: no cover - ten lost races in a row
            raise OutputLocked(f"{target}: could not take the lock {path} (other writers keep taking it)")
    except BaseException:
        _remove_empty(created)
        raise
    try:
        yield path
    finally:
        if _read(path) == record:
            path.unlink(missing_ok=True)
        _remove_empty(created)


def _print_note(line: str) -> None:
    print(f"topomod: note: {line}", file=sys.stderr)


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders (innermost first) that are still empty; stop at the first that is not."""
    for folder in folders:
        try:
            folder.rmdir()
        except OSError:  # not empty (the output is in it), or gone
            break


#: The temporary names of the writers: ``.<target>.<8 characters>.tmp`` (tempfile's mkstemp and mkdtemp beside the
#: target: :func:`topomod.files.replacing` for files, the report writer for its folder).
_TEMPORARY = re.compile(r"^\.(?P<target>.+)\.[a-z0-9_]{8}\.tmp$")


def remove_orphans(folder, *, kind: str, target: str | None = None, note=None) -> list[Path]:
    """Remove the temporary files or folders (``kind`` "file" or "folder") that a killed writer (SIGKILL, power
    loss: no clean-up ran) left in ``folder``; returns them.

    A temporary ``.<name>.<8 characters>.tmp`` is an orphan when no live writer holds the lock of its target
    ``<name>`` in ``folder``: the lock file ``.<name>.lock`` is absent, is held by this process (which has not
    started writing), or was left on this host by a PID that no longer runs (every topomod writer holds that lock while its temporary exists).  One held by a live process,
    by another host or by a lock that cannot be read is kept.  ``target``: consider that one name only.  Call it
    while holding the lock of the output that is about to be written (:func:`output_lock`).  ``note``: called
    with one line per removal (default: ``topomod: note: ...`` on stderr).
    """
    import shutil

    folder = Path(folder).resolve()  # where lock_path puts the locks
    try:
        entries = list(folder.iterdir())
    except OSError:  # absent, or not a folder: nothing to clean (the write itself will report the problem)
        return []
    host, removed = socket.gethostname(), []
    for entry in sorted(entries):
        match = _TEMPORARY.match(entry.name)
        if match is None or (target is not None and match["target"] != target):
            continue
        if (entry.is_dir() and not entry.is_symlink()) != (kind == "folder"):
            continue
        holder = _read(folder / f".{match['target']}.lock")
        ours = holder is not None and holder.get("host") == host and holder.get("pid") == os.getpid()
        if holder is not None and not ours and (not holder or holder.get("host") != host or _alive(holder["pid"])):
            continue  # a live writer's, another host's, or one that cannot be checked
        try:
            shutil.rmtree(entry) if kind == "folder" else entry.unlink()
        except OSError:
            continue
        removed.append(entry)
        (note or _print_note)(f"removed {entry}, left by a writer that no longer runs")
    return removed
