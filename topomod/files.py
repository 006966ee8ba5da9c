"""Writing files: one atomic writer and one JSON encoding for every output of topomod.

:func:`write_atomic` writes through a uniquely named temporary file in the target's folder and renames it
over the target, so a reader never sees a half-written file and a failure (full disk, Ctrl-C) leaves the old
file or nothing, and no temporary file.  The file gets the mode an ordinary ``open`` would give it (0666
less the umask, 0644 by default), not ``mkstemp``'s private 0600.  :func:`to_json` is the one JSON
encoding: NumPy scalars and arrays as Python numbers and lists, NaN and infinities as null.
:func:`replacing` is the same write for a library that needs a file name (h5py): it yields the temporary path.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import tempfile
from pathlib import Path

__all__ = ["write_atomic", "replacing", "to_json", "plain", "finite", "file_mode", "folder_mode", "table_digest"]


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def file_mode() -> int:
    """The mode ``open(path, 'w')`` gives a new file: 0o666 less the process umask (0o644 by default)."""
    return 0o666 & ~_umask()


def folder_mode() -> int:
    """The mode ``mkdir`` gives a new folder: 0o777 less the process umask (0o755 by default)."""
    return 0o777 & ~_umask()


@contextlib.contextmanager
def replacing(path):
    """Yield a uniquely named temporary path beside ``path`` (an empty file: ``.<name>.<random>.tmp``); when the
    block ends cleanly the file is fsync'ed, given the mode of an ordinary file and renamed over ``path``; on any
    exception (also Ctrl-C) it is removed and ``path`` is left as it was.  An OSError (a full disk, a file-size
    limit, no permission) is raised again naming ``path``, never the temporary name."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise _named(exc, path) from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, file_mode())
        os.replace(tmp, path)
    except OSError as exc:  # a full disk, a file-size limit, no permission: named by the target, never the tmp
        tmp.unlink(missing_ok=True)
        raise _named(exc, path) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` as an OSError of the same class naming ``path`` (the file the caller asked for), not the temporary
    file the error happened on; a library's error without errno (h5py) keeps its text."""
    if exc.errno is None:
        return OSError(None, str(exc), str(path))
    return type(exc)(exc.errno, exc.strerror, str(path)) if isinstance(exc.errno, int) else exc


def write_atomic(path, data: bytes | str) -> Path:
    """Write ``data`` (text as UTF-8, line ends as given) to ``path`` atomically (:func:`replacing`)."""
    path = Path(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
    return path


def plain(value):
    """A JSON-ready copy: NumPy scalars and arrays to Python numbers and lists, NaN and +-inf to None."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "tolist") and hasattr(value, "dtype"):  # numpy scalar or array
        return plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def finite(x) -> float | None:
    """``float(x)``, or None where it is NaN or infinite (a scalar of a JSON record)."""
    return plain(float(x))


def to_json(value, *, sort_keys: bool = False, default=None) -> str:
    """JSON text of ``plain(value)``, indented, ending with a newline; NaN never reaches the output."""
    return json.dumps(plain(value), indent=2, sort_keys=sort_keys, allow_nan=False, default=default) + "\n"


def table_digest(value) -> str:
    """The fingerprint value of one study table (after the overrides): ``"sha256 "`` + the hex digest of its
    canonical JSON (keys sorted).  ``topomod fit`` records it per table; ``--modification-from`` compares the
    [gear] table's with it."""
    text = json.dumps(value, sort_keys=True, default=str, allow_nan=True)
    return "sha256 " + hashlib.sha256(text.encode("utf-8")).hexdigest()
