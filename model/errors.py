"""Error and warning classes of the forward model.

Every bad input raises :class:`ModelInputError` (a ``ValueError``) with a whole
sentence: the parameter, the value and the valid range.  Geometric
impossibilities (K1 >= 1, undercut, overlapping pins) raise the subclass
:class:`GeometryError`.  Non-convergence of an iterative solver is never an
exception: it is a per-sample flag plus a :class:`ConvergenceWarning`.  A
variant chosen by name is looked up with :func:`choose`, whose error lists the
names its registry allows.
"""

from __future__ import annotations

import numpy as np


class ModelInputError(ValueError):
    """A parameter is outside its valid range; the message names both."""


class GeometryError(ModelInputError):
    """The gear cannot exist: curtate coefficient K1 >= 1, undercut, overlapping pins."""


class ConvergenceWarning(RuntimeWarning):
    """An iterative solver stopped at its iteration cap for some samples."""


def describe(value) -> str:
    """Short text for a (possibly array) value in an error message."""
    try:
        arr = np.asarray(value)
        if arr.ndim == 0:
            return f"{arr.item()!r}"
        bad = arr.ravel()
        return f"array of shape {arr.shape} (first values {bad[:3].tolist()})"
    except Exception:  # pragma: no cover - repr of an exotic object
        return repr(value)


def choose(name: str, registry, what: str):
    """Look ``name`` up in a registry dict; the error lists the allowed names."""
    try:
        return registry[name]
    except (KeyError, TypeError):
        allowed = ", ".join(repr(k) for k in registry)
        raise ModelInputError(f"{what} = {name!r} is not known; allowed: {allowed}") from None
