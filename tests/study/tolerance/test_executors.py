"""topomod.study.tolerance.executors: ordered, bounded, bit-identical chunk maps in process, on processes and on Dask.

The Dask tests run against an in-process ``LocalCluster`` (two single-thread
workers), closed at the end of the module.  The worker processes of
``Processes`` import ``toy_task`` from this module by name, so the repository
root is put on ``sys.path`` (they inherit it) rather than relying on the
working directory.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from contextlib import closing
from pathlib import Path

import numpy as np
import pytest

from topomod.model.errors import ModelInputError
from topomod.study.tolerance.executors import ChunkError, DaskCluster, Executor, InProcess, Processes, make_executor

ROOT = Path(__file__).resolve().parents[3]
N_CHUNKS = 12
KINDS = ["inprocess", "processes", "dask"]


def toy_task(spec, index):
    """One chunk: draws from its own spawned stream and some float arithmetic; may sleep or fail."""
    if index == spec.get("fail_at"):
        raise ValueError(f"toy failure at {index}")
    if index == spec.get("die_at"):
        os._exit(3)  # a worker process dying
    time.sleep(spec.get("delay", {}).get(index, 0.0))
    rng = np.random.default_rng(np.random.SeedSequence(spec["seed"]).spawn(spec["n_chunks"])[index])
    x = rng.standard_normal(spec["chunk_size"])
    y = np.exp(np.sin(x) * spec["scale"]) / (1.0 + x * x) + np.sqrt(np.abs(x)) ** 3
    return {"x": x, "y": y, "moments": np.array([y.sum(), (y * y).sum(), np.cumsum(y)[-1]])}


class CountingSpec(dict):
    """A spec that counts how often the main process pickles it."""

    pickles = 0

    def __reduce__(self):
        type(self).pickles += 1
        return (CountingSpec, (dict(self),))


def toy_spec(**extra):
    return {"seed": 20240611, "n_chunks": N_CHUNKS, "chunk_size": 1000, "scale": 0.37, **extra}


@pytest.fixture(scope="module")
def dask_cluster():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                       dashboard_address=None)
    try:
        yield cluster
    finally:
        cluster.close()


@pytest.fixture
def dask_address(dask_cluster):
    return dask_cluster.scheduler_address


@pytest.fixture
def make(request, monkeypatch):
    """``make(kind)`` -> a new executor of that kind (closed after the test)."""
    made = []

    def factory(kind):
        if kind == "inprocess":
            ex = InProcess()
        elif kind == "processes":
            monkeypatch.syspath_prepend(str(ROOT))  # the spawned workers import this module
            ex = Processes(2)
        else:
            ex = DaskCluster(request.getfixturevalue("dask_address"))
        made.append(ex)
        return ex

    yield factory
    for ex in made:
        ex.close()


def run(ex, spec, indices=range(N_CHUNKS), **kwargs):
    with closing(ex.map_ordered(toy_task, spec, indices, **kwargs)) as gen:
        return list(gen)


def assert_identical(got, expected):
    assert [i for i, _ in got] == [i for i, _ in expected]
    for (_, a), (_, b) in zip(got, expected):
        assert a.keys() == b.keys()
        for key in a:
            assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape
            assert a[key].tobytes() == b[key].tobytes(), key  # bit for bit, NaN-safe


@pytest.fixture(scope="module")
def reference():
    """The plain loop, without any executor."""
    spec = toy_spec()
    return [(i, toy_task(spec, i)) for i in range(N_CHUNKS)]


@pytest.mark.parametrize("kind", KINDS)
def test_bit_identical_in_order(make, kind, reference):
    """Chunk 0 finishes last (it sleeps), yet results come in chunk order and equal the plain loop's bytes."""
    spec = toy_spec(delay={0: 0.3, 5: 0.1})
    got = run(make(kind), spec, max_in_flight=4)
    assert_identical(got, reference)


@pytest.mark.parametrize("kind", ["processes", "dask"])
def test_spec_sent_once_per_worker(make, kind, reference):
    """Spec pickled at most once per worker (2 of them), not once per chunk; re-used by a second map."""
    CountingSpec.pickles = 0
    ex = make(kind)
    spec = CountingSpec(toy_spec())
    assert_identical(run(ex, spec), reference)
    assert_identical(run(ex, spec, indices=range(3)), reference[:3])
    assert CountingSpec.pickles <= 2


@pytest.mark.parametrize("kind", KINDS)
def test_early_stop(make, kind):
    """Stop after chunk k: exactly chunks 0..k, never more than max_in_flight chunks ahead, no process left."""
    k, limit = 4, 3
    before = set(multiprocessing.active_children())
    pulled = []

    def indices():
        for i in range(1000):
            pulled.append(i)
            yield i

    ex = make(kind)
    seen = []
    with closing(ex.map_ordered(toy_task, toy_spec(n_chunks=1000), indices(), max_in_flight=limit)) as gen:
        for index, result in gen:
            seen.append(index)
            if kind == "processes":
                assert set(multiprocessing.active_children()) - before, "no worker process is running"
            if index == k:
                break
    assert seen == list(range(k + 1))
    assert max(pulled) <= k + limit
    if kind == "inprocess":
        assert pulled == seen
    ex.close()
    assert set(multiprocessing.active_children()) <= before


def test_early_stop_releases_dask_tasks(make, dask_cluster):
    """After the stop and close, the scheduler holds no task of ours: neither chunks nor the scattered spec."""
    ex = make("dask")
    with closing(ex.map_ordered(toy_task, toy_spec(n_chunks=100), range(100))) as gen:
        assert [i for i, _ in zip(range(3), gen)] == [0, 1, 2]
        assert dask_cluster.scheduler.tasks  # the spec and the chunks in flight
    ex.close()
    deadline = time.monotonic() + 5.0
    while dask_cluster.scheduler.tasks and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not dask_cluster.scheduler.tasks


@pytest.mark.parametrize("kind", KINDS)
def test_error_names_chunk(make, kind, reference):
    """An exception in chunk 3 comes back as ChunkError 'chunk 3' after chunks 0..2; the executor stays usable."""
    ex = make(kind)
    seen = []
    with pytest.raises(ChunkError, match=r"^chunk 3 failed: ValueError: toy failure at 3") as info:
        with closing(ex.map_ordered(toy_task, toy_spec(fail_at=3), range(N_CHUNKS))) as gen:
            for index, _ in gen:
                seen.append(index)
    assert seen == [0, 1, 2]
    assert info.value.index == 3
    assert isinstance(info.value.__cause__, ValueError)
    assert_identical(run(ex, toy_spec(), indices=range(2)), reference[:2])


def test_dead_worker_is_a_chunk_error_and_the_pool_restarts(make, reference):
    """A worker process dying fails the first chunk not yet delivered; the next map starts a new pool.

    One chunk in flight makes it deterministic: chunks 0 and 1 are delivered before chunk 2 is submitted,
    chunk 2 is alone in the pool when its worker dies, and nothing else is submitted before its result."""
    ex = make("processes")
    with pytest.raises(ChunkError, match=r"^chunk 2 failed: BrokenProcessPool") as info:
        run(ex, toy_spec(die_at=2), max_in_flight=1)
    assert info.value.index == 2
    assert_identical(run(ex, toy_spec(), indices=range(2)), reference[:2])


def test_dead_worker_with_chunks_in_flight_is_a_chunk_error(make, reference):
    """With two chunks in flight the death may break the pool while a result is awaited (chunk 1 or 2 fails)
    or while the next chunk is submitted (the oldest undelivered chunk, 1 or 2, fails): in every order a
    ChunkError, never a raw BrokenProcessPool."""
    ex = make("processes")
    with pytest.raises(ChunkError, match=r"^chunk [12] failed: BrokenProcessPool"):
        run(ex, toy_spec(die_at=2), max_in_flight=2)
    assert_identical(run(ex, toy_spec(), indices=range(2)), reference[:2])


def test_processes_one_spec_at_a_time(make):
    """Two open maps may share a spec object; a different spec while one is open is refused."""
    ex = make("processes")
    spec = toy_spec()
    with closing(ex.map_ordered(toy_task, spec, range(4))) as first:
        assert next(first)[0] == 0
        with closing(ex.map_ordered(toy_task, spec, range(2))) as second:
            assert [i for i, _ in second] == [0, 1]
        with pytest.raises(RuntimeError, match="different spec is still open"):
            next(ex.map_ordered(toy_task, toy_spec(), range(2)))
        assert [i for i, _ in first] == [1, 2, 3]


def test_error_after_stop_is_never_seen():
    """A failing chunk beyond the stopping point is discarded like any other chunk there."""
    with closing(InProcess().map_ordered(toy_task, toy_spec(fail_at=5), range(N_CHUNKS))) as gen:
        assert [i for i, _ in zip(range(5), gen)] == [0, 1, 2, 3, 4]


@pytest.mark.parametrize("bad", [0, -1, True, 1.5])
def test_max_in_flight_validated(bad):
    with pytest.raises(ValueError, match="max_in_flight must be an integer >= 1"):
        InProcess().map_ordered(toy_task, toy_spec(), range(3), max_in_flight=bad)


def test_default_in_flight_is_twice_workers(make):
    ex = make("processes")
    assert ex.workers == 2
    pulled = []

    def indices():
        for i in range(100):
            pulled.append(i)
            yield i

    with closing(ex.map_ordered(toy_task, toy_spec(n_chunks=100), indices())) as gen:
        next(gen)
    assert max(pulled) == 4  # chunk 0 yielded, chunks 1..4 in flight


@pytest.mark.parametrize("kind", KINDS)
def test_closed_executor_refuses_work(make, kind):
    """Closing the executor ends an open map (RuntimeError on its next step) and refuses new ones."""
    ex = make(kind)
    gen = ex.map_ordered(toy_task, toy_spec(), range(N_CHUNKS), max_in_flight=2)
    assert next(gen)[0] == 0
    ex.close()
    with pytest.raises(RuntimeError, match="was closed while map_ordered was running"):
        next(gen)
    with pytest.raises(RuntimeError, match="is closed"):
        ex.map_ordered(toy_task, toy_spec(), range(3))


@pytest.mark.parametrize("workers", [None, 1])
def test_make_executor_in_process(workers):
    assert isinstance(make_executor(workers, None), InProcess)


def test_make_executor_processes():
    with make_executor(3, None) as ex:  # the pool starts only with the first map
        assert isinstance(ex, Processes) and ex.workers == 3


@pytest.mark.parametrize("workers", [None, 1])
def test_make_executor_dask(dask_address, workers):
    with make_executor(workers, dask_address) as ex:
        assert isinstance(ex, DaskCluster) and isinstance(ex, Executor)
        assert ex.workers == 2


@pytest.mark.parametrize("bad", [0, -3, 2.0, True, "2"])
def test_make_executor_rejects_bad_workers(bad):
    with pytest.raises(ModelInputError, match=r"--workers N must be an integer >= 1"):
        make_executor(bad, None)


def test_make_executor_workers_and_scheduler_exclusive():
    with pytest.raises(ValueError, match=r"--workers 2 and --scheduler tcp://h:8786 are mutually exclusive"):
        make_executor(2, "tcp://h:8786")


@pytest.mark.parametrize("bad", ["", "  ", 8786])
def test_make_executor_rejects_bad_scheduler(bad):
    with pytest.raises(ValueError, match=r"--scheduler ADDRESS must be a Dask scheduler address"):
        make_executor(None, bad)


def test_processes_rejects_bad_workers():
    with pytest.raises(ValueError, match="workers must be an integer >= 1, got 0"):
        Processes(0)


def test_dask_missing_names_the_extra(monkeypatch):
    for name in ("dask.distributed", "distributed"):
        monkeypatch.setitem(sys.modules, name, None)  # `import` of a None entry raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'topomod\[dask\]'"):
        DaskCluster("tcp://127.0.0.1:8786")
