"""topomod.files: the one atomic writer (mode from the umask, nothing left on failure) and the one JSON encoding."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pytest

from topomod.files import plain, to_json, write_atomic


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_written_files_get_the_mode_of_the_umask(tmp_path, umask):
    """Not mkstemp's private 0600: 0666 less the umask, as open() would give (0644 with the usual 022)."""
    old = os.umask(umask)
    try:
        path = write_atomic(tmp_path / "out.json", "{}\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    assert path.read_text() == "{}\n"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "fit.json"
    path.write_text("old")

    def fail(*args):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(OSError, match="No space left"):
        write_atomic(path, "new")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["fit.json"]


def test_json_encodes_numpy_and_non_finite_values_as_null():
    record = {"tau": np.array([1.5, np.nan]), "n": np.int64(3), "p": float("inf"), "ok": np.bool_(True),
              "nested": [{"x": -math.inf}]}
    assert json.loads(to_json(record)) == {"tau": [1.5, None], "n": 3, "p": None, "ok": True, "nested": [{"x": None}]}
    assert plain((1, np.float64(2.0))) == [1, 2.0]


def test_replacing_gives_unique_temporary_names_beside_the_target_and_renames_on_success(tmp_path):
    from topomod.files import replacing

    target = tmp_path / "chain.h5"
    with replacing(target) as first, replacing(target) as second:  # two writers at once never share a name
        assert first != second and first.parent == second.parent == tmp_path
        assert first.name.startswith(".chain.h5.") and first.name.endswith(".tmp") and first.exists()
        first.write_bytes(b"one")
        second.write_bytes(b"two")
    assert target.read_bytes() == b"one" and [p.name for p in tmp_path.iterdir()] == ["chain.h5"]
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~_umask()


@pytest.mark.parametrize("exc", [OSError(28, "No space left on device"), KeyboardInterrupt()])
def test_replacing_removes_its_temporary_file_on_any_failure(tmp_path, exc):
    from topomod.files import replacing

    target = tmp_path / "chain.h5"
    target.write_bytes(b"old")
    with pytest.raises(type(exc)):
        with replacing(target) as tmp:
            tmp.write_bytes(b"half")
            raise exc
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["chain.h5"]


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask
