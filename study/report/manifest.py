"""Run manifest and atomic file writing: every run is reproducible from its manifest.

The manifest records the seed, the sha256 of the study file, the study after
overrides, the overrides, the git commit of the code (and whether the work tree
was dirty), the package versions and the command line.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
from importlib import metadata
from pathlib import Path

__all__ = ["git_commit", "package_versions", "build_manifest", "run_id", "write_text_atomic"]

PACKAGES = ("topomod", "numpy", "scipy", "pandas", "matplotlib", "emcee", "nlopt", "h5py")


def git_commit() -> dict:
    """Commit and dirty flag of the checkout this code runs from; None where git is unavailable."""
    here = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True,
                                timeout=10, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                                    capture_output=True, text=True, timeout=10, check=True).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": dirty}


def package_versions() -> dict:
    """Installed versions of Python and of the packages the results depend on."""
    versions = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def run_id(study, seed, now: _dt.datetime | None = None) -> str:
    """``YYYYmmddTHHMMSSZ-<hash>``: UTC time and a short hash of study, overrides and seed."""
    now = now or _dt.datetime.now(_dt.timezone.utc)
    digest = hashlib.sha256(f"{study.source_sha256}|{list(study.overrides)}|{seed}".encode()).hexdigest()[:8]
    return f"{now:%Y%m%dT%H%M%SZ}-{digest}"


def build_manifest(study, *, seed, command: list[str], run: str, fast: bool) -> dict:
    """The manifest of one run."""
    return {
        "run_id": run,
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "seed": seed,
        "fast": fast,
        "study": {"name": study.name, "path": None if study.path is None else str(study.path),
                  "sha256": study.source_sha256, "overrides": list(study.overrides), "document": study.document},
        "code": git_commit(),
        "versions": package_versions(),
        "platform": platform.platform(),
        "command": command,
    }


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def dumps(data) -> str:
    """JSON text with NaN refused (the records carry None for missing values)."""
    return json.dumps(data, indent=2, sort_keys=True, allow_nan=False) + "\n"


def command_line(argv) -> list[str]:
    return ["topomod", *(sys.argv[1:] if argv is None else list(argv))]
