"""Where the chunks of a Monte Carlo study run: in process, on local processes or on a Dask cluster.

The tolerance study cuts its samples into chunks of a fixed size (never dependent
on the number of workers) and maps a pure function
``task(spec, index) -> dict[str, numpy.ndarray]`` over the chunk indices; the main
process reduces the results strictly in chunk order.  An executor only decides
where a chunk runs, so every executor gives the same numbers bit for bit.

:meth:`Executor.map_ordered` yields ``(index, result)`` in the order of
``indices``, buffering chunks that finish early, with at most ``max_in_flight``
chunks submitted but not yet yielded (default ``2 * workers``), so memory stays
bounded however many chunks there are; ``indices`` may be a lazy iterator.  A
stopping rule stops early by closing the generator (``gen.close()``,
``contextlib.closing`` or closing the executor): pending chunks are cancelled,
chunks already computed beyond the last one yielded are discarded, and no new
chunk is submitted.  A chunk that raises surfaces as :class:`ChunkError`, with the
chunk index in its message and the task's exception as ``__cause__``, when the
iteration reaches that chunk (so a stop before it never sees it).

``spec`` (study definition and any large arrays) is sent once: to each worker
process through the pool initializer, or to every Dask worker by one
``scatter(broadcast=True)``; it is re-used while the same object (by identity) is
passed again, so do not mutate it between calls.  ``fn`` is pickled by reference
with each task, so it must be a module-level function importable by the workers.

Executors: :class:`InProcess` (a plain loop, the default), :class:`Processes`
(``concurrent.futures.ProcessPoolExecutor`` with the ``spawn`` start method),
:class:`DaskCluster` (``dask.distributed.Client``; optional, ``pip install
'topomod[dask]'``).  :func:`make_executor` implements the CLI options
``--workers N`` and ``--scheduler ADDRESS``.
"""

from __future__ import annotations

import multiprocessing
import numbers
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from itertools import islice
from typing import Any

from topomod.model.errors import ModelInputError

__all__ = ["ChunkError", "Executor", "InProcess", "Processes", "DaskCluster", "make_executor"]

#: ``fn(spec, index) -> result`` (in the study, ``result`` is ``dict[str, numpy.ndarray]``).
Task = Callable[[Any, int], Any]

DASK_INSTALL_HINT = "pip install 'topomod[dask]'"


class ChunkError(RuntimeError):
    """A chunk task raised; ``index`` is the chunk and ``__cause__`` the task's own exception."""

    def __init__(self, index: int, message: str):
        super().__init__(index, message)
        self.index = index
        self.message = message

    def __str__(self) -> str:
        return self.message


#: Seconds to wait for a Dask scheduler to answer (--scheduler-timeout).
SCHEDULER_TIMEOUT = 10.0


def _chunk_error(index: int, exc: BaseException) -> ChunkError:
    return ChunkError(index, f"chunk {index} failed: {type(exc).__name__}: {exc}")


def _check_count(name: str, value) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
        raise ModelInputError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


class Executor:
    """Runs ``fn(spec, index)`` over chunk indices; yields ``(index, result)`` in the order given.

    Subclasses with futures implement ``_prepare``, ``_submit``, ``_result``,
    ``_cancel`` and ``close``; the ordered, bounded window is shared.  Use as a
    context manager, or call :meth:`close`.
    """

    _closed = False
    _active = 0  # map_ordered generators running on this executor

    @property
    def workers(self) -> int:
        """Chunks that run at the same time [-]."""
        return 1

    def map_ordered(self, fn: Task, spec, indices: Iterable[int], *,
                    max_in_flight: int | None = None) -> Iterator[tuple[int, Any]]:
        """``(index, fn(spec, index))`` for each index, in the order of ``indices``.

        Parameters
        ----------
        fn : callable
            Pure, module-level ``fn(spec, index)``.
        spec : object
            Passed unchanged to every call; sent to the workers once.
        indices : iterable of int
            Chunk indices, consumed lazily (at most ``max_in_flight`` ahead of the
            last one yielded).
        max_in_flight : int, optional
            Chunks submitted but not yet yielded, >= 1 [-]; default ``2 * workers``.

        Returns
        -------
        generator of (int, object)
            Close it to stop early; pending chunks are cancelled.

        Raises
        ------
        ChunkError
            When the iteration reaches a chunk whose task raised.
        """
        if self._closed:
            raise RuntimeError(f"{self!r} is closed")
        limit = 2 * self.workers if max_in_flight is None else _check_count("max_in_flight", max_in_flight)
        return self._map(fn, spec, iter(indices), limit)

    def _map(self, fn, spec, indices, limit):
        pending: deque = deque()  # (index, future) in submission order
        self._active += 1
        try:
            handle = self._prepare(spec)

            def submit(index):
                try:
                    future = self._submit(fn, handle, index)
                except Exception as exc:  # e.g. BrokenProcessPool: a worker died since the last result
                    # the first chunk not yet delivered is the one that failed, as for a failing result
                    raise _chunk_error(pending[0][0] if pending else index, exc) from exc
                pending.append((index, future))

            for index in islice(indices, limit):
                submit(index)
            while pending:
                if self._closed:
                    raise RuntimeError(f"{self!r} was closed while map_ordered was running")
                index, future = pending.popleft()
                try:
                    result = self._result(future)
                except Exception as exc:
                    raise _chunk_error(index, exc) from exc
                # Refill before yielding, so the workers stay busy while the caller reduces.
                for nxt in islice(indices, 1):
                    submit(nxt)
                yield index, result
        finally:
            self._active -= 1
            if pending:
                self._cancel([future for _, future in pending])

    def _prepare(self, spec):
        """Send ``spec`` to the workers (once per spec object); return what ``_submit`` passes on."""
        raise NotImplementedError

    def _submit(self, fn, handle, index):
        raise NotImplementedError

    def _result(self, future):
        raise NotImplementedError

    def _cancel(self, futures) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Cancel pending chunks and release the workers; idempotent."""
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


class InProcess(Executor):
    """A plain loop in the calling process: one chunk at a time, nothing sent anywhere."""

    def _map(self, fn, spec, indices, limit):
        for index in indices:
            if self._closed:
                raise RuntimeError(f"{self!r} was closed while map_ordered was running")
            try:
                result = fn(spec, index)
            except Exception as exc:
                raise _chunk_error(index, exc) from exc
            yield index, result

    def __repr__(self) -> str:
        return "InProcess()"


# Worker side of Processes: the pool initializer stores the spec once per process.
_WORKER_SPEC = None


def _init_worker(spec) -> None:
    global _WORKER_SPEC
    _WORKER_SPEC = spec


def _run_chunk(fn, index):
    return fn(_WORKER_SPEC, index)


class Processes(Executor):
    """``workers`` local processes (``ProcessPoolExecutor``, ``spawn`` start method).

    ``spawn`` behaves the same on every platform and never forks a process holding
    threads.  The pool starts on the first :meth:`map_ordered` and again when a
    different ``spec`` object is passed (the spec travels in the pool initializer,
    once per worker, never with a task).  A program that uses this must guard its
    entry point with ``if __name__ == "__main__":`` (the ``topomod`` script and
    ``python -m topomod`` do).
    """

    def __init__(self, workers: int):
        self._workers = _check_count("workers", workers)
        self._context = multiprocessing.get_context("spawn")
        self._pool: ProcessPoolExecutor | None = None
        self._spec = None
        self._broken = False

    @property
    def workers(self) -> int:
        return self._workers

    def _prepare(self, spec):
        if self._pool is not None and spec is self._spec and not self._broken:
            return None
        if self._active > 1:
            raise RuntimeError("Processes: another map_ordered with a different spec is still open; close it first")
        self._shutdown()
        self._pool = ProcessPoolExecutor(max_workers=self._workers, mp_context=self._context,
                                         initializer=_init_worker, initargs=(spec,))
        self._spec, self._broken = spec, False
        return None

    def _submit(self, fn, handle, index):
        return self._pool.submit(_run_chunk, fn, index)

    def _result(self, future):
        try:
            return future.result()
        except BrokenProcessPool:
            self._broken = True  # a worker died: the next map starts a new pool
            raise

    def _cancel(self, futures) -> None:
        for future in futures:
            future.cancel()

    def _shutdown(self) -> None:
        if self._pool is not None:
            # Running chunks finish (they are short); queued ones are cancelled; workers exit.
            self._pool.shutdown(wait=True, cancel_futures=True)
        self._pool, self._spec = None, None

    def close(self) -> None:
        super().close()
        self._shutdown()

    def __repr__(self) -> str:
        return f"Processes({self._workers})"


class DaskCluster(Executor):
    """The workers of a running Dask cluster, through ``dask.distributed.Client(address)``.

    ``address`` is a scheduler address such as ``"tcp://host:8786"`` (or anything
    ``Client`` accepts, e.g. a ``LocalCluster``).  ``spec`` is scattered once to
    every worker; tasks are submitted with ``pure=False`` and gathered in order.
    The workers need topomod installed (``fn`` is pickled by reference).
    :meth:`close` closes the client, not the cluster.  Dask is optional: without
    it this raises ImportError naming ``pip install 'topomod[dask]'``.
    """

    def __init__(self, address, timeout: float = SCHEDULER_TIMEOUT):
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ImportError(f"DaskCluster (--scheduler) needs dask.distributed: {DASK_INSTALL_HINT}") from exc
        self.address = address
        try:
            self.client = Client(address, set_as_default=False, timeout=timeout)
        except (OSError, TimeoutError) as exc:  # no scheduler there, or it did not answer in time
            raise ModelInputError(f"--scheduler {address}: no Dask scheduler answered within {timeout:g} s "
                                  f"({type(exc).__name__}); start one (dask scheduler) or check the address") from None
        self._spec = None
        self._spec_future = None

    @property
    def workers(self) -> int:
        """Threads of the cluster's workers right now (at least 1) [-]."""
        return max(1, sum(self.client.nthreads().values()))

    def _prepare(self, spec):
        if self._spec_future is not None and spec is self._spec:
            return self._spec_future
        if self._active > 1:
            raise RuntimeError("DaskCluster: another map_ordered with a different spec is still open; close it first")
        self._release_spec()
        # A one-element list, so that a dict or list spec is scattered as one object;
        # hash=False: a random key, no hashing of large arrays.
        self._spec_future = self.client.scatter([spec], broadcast=True, hash=False)[0]
        self._spec = spec
        return self._spec_future

    def _submit(self, fn, handle, index):
        return self.client.submit(fn, handle, index, pure=False)

    def _result(self, future):
        return future.result()

    def _cancel(self, futures) -> None:
        if not self._closed:
            self.client.cancel(futures)

    def _release_spec(self) -> None:
        if self._spec_future is not None:
            self._spec_future.release()
        self._spec, self._spec_future = None, None

    def close(self) -> None:
        if self._closed:
            return
        self._release_spec()
        super().close()
        self.client.close()

    def __repr__(self) -> str:
        return f"DaskCluster({self.address!r})"


def make_executor(workers: int | None = None, scheduler: str | None = None,
                  scheduler_timeout: float = SCHEDULER_TIMEOUT) -> Executor:
    """The executor of the CLI options ``--workers N`` and ``--scheduler ADDRESS``.

    Parameters
    ----------
    workers : int, optional
        ``--workers N``, N >= 1: 1 (or None) runs in process, N > 1 on N local processes.
    scheduler : str, optional
        ``--scheduler ADDRESS``: a Dask scheduler address; excludes ``--workers`` > 1.
    scheduler_timeout : float
        ``--scheduler-timeout SECONDS``: how long to wait for the scheduler [s].

    Raises
    ------
    ModelInputError
        (a ValueError) for a bad N, an empty address, both options at once, or a scheduler that does not
        answer within ``scheduler_timeout``.
    ImportError
        For ``--scheduler`` without dask installed.
    """
    if workers is not None:
        workers = _check_count("--workers N", workers)
    if scheduler is None:
        return InProcess() if workers in (None, 1) else Processes(workers)
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ModelInputError(f"--scheduler ADDRESS must be a Dask scheduler address such as "
                              f"tcp://host:8786, got {scheduler!r}")
    if workers is not None and workers > 1:
        raise ModelInputError(f"--workers {workers} and --scheduler {scheduler} are mutually exclusive: "
                              "--workers N runs N local processes, --scheduler ADDRESS the workers of a "
                              "Dask cluster")
    return DaskCluster(scheduler, timeout=scheduler_timeout)
