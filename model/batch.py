"""Batch helpers: the sample count of a set of parameters, columns against a per-pin axis, slicing, chunking.

A parameter is ``()`` or ``(S,)``; against a per-pin or per-point axis it is taken
as a column (:func:`column`), and the solvers that work on a flat sample axis
broadcast it once to ``(n,)`` or ``(n, k)`` (:func:`flatten`).

Per-pin arrays of tens of thousands of samples do not fit in cache; the public
batched entries evaluate cache-sized chunks of samples in turn (a loop over
chunks, never over samples) and concatenate the results.  The chunk size is a
constant, independent of the number of workers, so results never depend on it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["CHUNK", "batch_shape", "batch_size", "column", "flatten", "take", "take_rows", "concat", "chunked"]

#: Samples per chunk of the batched entries (about 1 MB per per-pin array).
CHUNK = 2048


def _fields(obj):
    return [(f.name, getattr(obj, f.name)) for f in dataclasses.fields(obj)]


def batch_shape(*objs) -> tuple:
    """Batch shape ``()`` or ``(S,)`` of parameter dataclasses and arrays: the broadcast of their leading axes."""
    shapes = []
    for obj in objs:
        if obj is None or isinstance(obj, (str, bool, int)):
            continue
        if dataclasses.is_dataclass(obj):
            shapes.append(batch_shape(*(v for _, v in _fields(obj))))
        elif isinstance(obj, tuple):
            shapes.append(batch_shape(*obj))
        else:
            shapes.append(np.shape(obj)[:1])  # the sample axis leads; per-pin columns follow it
    return np.broadcast_shapes(*shapes) if shapes else ()


def batch_size(batch: tuple) -> int:
    """Number of samples n of a batch shape ``()`` (one sample) or ``(S,)``."""
    return math.prod(batch)  # math.prod(()) = 1


def column(x) -> np.ndarray:
    """A sample parameter against a trailing per-pin or per-point axis: ``()`` stays ``()``, ``(S,)`` becomes ``(S, 1)``."""
    x = np.asarray(x, dtype=float)
    return x[:, None] if x.ndim == 1 else x


def flatten(value, batch: tuple, trailing: tuple = (), dtype=float) -> np.ndarray:
    """``value`` broadcast to ``batch + trailing`` and reshaped to ``(n,) + trailing``, n = :func:`batch_size`.

    The result may be a read-only view of ``value``; copy it before writing into it.
    """
    return np.broadcast_to(np.asarray(value, dtype), batch + trailing).reshape((batch_size(batch),) + trailing)


def take(obj, sl: slice):
    """The samples ``sl`` of a parameter dataclass (or array); scalars and shared fields stay as they are."""
    if obj is None or isinstance(obj, (str, bool, int, float)):
        return obj
    if dataclasses.is_dataclass(obj):
        return dataclasses.replace(obj, **{k: take(v, sl) for k, v in _fields(obj) if dataclasses.fields(obj)})
    if isinstance(obj, tuple):
        return tuple(take(v, sl) for v in obj)
    arr = np.asarray(obj)
    return arr[sl] if arr.ndim >= 1 else obj


def take_rows(obj, rows: np.ndarray, n: int):
    """A parameter dataclass with every field of leading axis n (or 1) taken at ``rows`` (e.g. each sample repeated
    for its crank phases); nested dataclasses and tuples likewise, scalars and other fields as they are."""
    if obj is None or not dataclasses.is_dataclass(obj):
        return obj

    def pick(value):
        if dataclasses.is_dataclass(value):
            return take_rows(value, rows, n)
        if isinstance(value, tuple):
            return tuple(pick(v) for v in value)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] in (1, n):
            return np.broadcast_to(value, (n,) + value.shape[1:])[rows]
        return value

    return dataclasses.replace(obj, **{f.name: pick(getattr(obj, f.name)) for f in dataclasses.fields(obj)})


def concat(parts: list):
    """Concatenate chunk results (dataclasses of arrays, arrays, or scalars shared by all chunks)."""
    first = parts[0]
    if isinstance(first, dict):
        return {k: concat([p[k] for p in parts]) for k in first}
    if dataclasses.is_dataclass(first):
        return dataclasses.replace(first, **{f.name: concat([getattr(p, f.name) for p in parts])
                                             for f in dataclasses.fields(first)})
    if isinstance(first, np.ndarray) and first.ndim >= 1:
        return np.concatenate(parts, axis=0)
    return first


def chunked(fn, size: int, *args, chunk: int = CHUNK, **kwargs):
    """Evaluate ``fn(*args, **kwargs)`` on chunks of ``size`` samples and concatenate the results.

    Every array argument (and dataclass field) with a leading axis of length
    ``size`` is sliced; anything else is passed whole.
    """
    if size <= chunk:
        return fn(*args, **kwargs)
    parts = []
    for start in range(0, size, chunk):
        sl = slice(start, min(start + chunk, size))
        pick = lambda v: take(v, sl) if _is_batched(v, size) else v
        parts.append(fn(*(pick(a) for a in args), **{k: pick(v) for k, v in kwargs.items()}))
    return concat(parts)


def _is_batched(value, size) -> bool:
    if dataclasses.is_dataclass(value):
        return True
    return isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == size
