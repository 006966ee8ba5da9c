"""topomod.streams: one SeedSequence tree per seed, children fixed by name; and no ad-hoc seeding in the library."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from topomod import streams

ROOT = Path(__file__).resolve().parent.parent


def test_named_streams_are_fixed_children_of_the_seed():
    """Child (k,) of SeedSequence(seed) for the k-th name, whatever was spawned before (spawn is stateful)."""
    root = np.random.SeedSequence(20261213)
    root.spawn(3)  # an earlier spawn moves spawn()'s children, not the named streams
    for k, name in enumerate(streams.STREAMS):
        s = streams.stream(20261213, name)
        assert s.spawn_key == (k,) and s.entropy == 20261213
        expected = np.random.default_rng(np.random.SeedSequence(20261213).spawn(k + 1)[k]).random(4)
        assert np.array_equal(streams.generator(20261213, name).random(4), expected)
    assert streams.spawn_keys(5) == {name: [k] for k, name in enumerate(streams.STREAMS)}


def test_no_two_streams_share_numbers_and_chunks_are_grandchildren():
    draws = {name: streams.generator(7, name).random(8) for name in streams.STREAMS}
    assert len({d.tobytes() for d in draws.values()}) == len(streams.STREAMS)
    chunk = streams.child(streams.stream(7, "monte_carlo"), 3)
    assert chunk.spawn_key == (0, 3)
    emcee = streams.stream(7, "emcee")
    assert streams.child(emcee, 1).spawn_key == (list(streams.STREAMS).index("emcee"), 1)
    with pytest.raises(KeyError, match="unknown random stream"):
        streams.stream(7, "monte-carlo")


def test_allocation_draws_are_not_the_reports_quasi_monte_carlo_points():
    from topomod.study.studyfile.schema import load_study
    from topomod.study.tolerance.montecarlo import ChunkSpec, draws

    study = load_study(ROOT / "study" / "seed.toml")
    kw = dict(study=study, method="qmc", seed=3, phases=np.zeros(1), samples=64)
    report, allocation = draws(ChunkSpec(**kw), 0), draws(ChunkSpec(**kw, stream="allocation_draws"), 0)
    assert report.shape == allocation.shape and not np.allclose(report, allocation)


def test_library_code_seeds_only_through_the_streams():
    """No default_rng(<constant>), no 'seed + <offset>' and no SeedSequence(..., spawn_key=...) outside
    topomod/streams.py in the library (inference/simulate.py seeds its one run's noise with SeedSequence(seed))."""
    bad = re.compile(r"default_rng\(\s*\d|seed\s*\+\s*\d|spawn_key\s*=|\.spawn\(")
    found = []
    for folder in ("model", "inference", "study", "topomod"):
        for path in (ROOT / folder).rglob("*.py"):
            if path.name == "streams.py":
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if bad.search(line.split("#")[0]):
                    found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)
