"""Error and warning classes of the forward model.

Every bad input raises :class:`ModelInputError` (a ``ValueError``) with a whole
sentence: the parameter, the value and the valid range.  Geometric
impossibilities (K1 >= 1, undercut, overlapping pins) raise the subclass
:class:`GeometryError`.  Non-convergence of an iterative solver is never an
exception: it is a per-sample flag plus a :class:`ConvergenceWarning`.
"""

from __future__ import annotations


class ModelInputError(ValueError):
    """A parameter is outside its valid range; the message names both."""


class GeometryError(ModelInputError):
    """The gear cannot exist: curtate coefficient K1 >= 1, undercut, overlapping pins."""


class ConvergenceWarning(RuntimeWarning):
    """An iterative solver stopped at its iteration cap for some samples."""


def describe(value) -> str:
    """Short text for a (possibly array) value in an error message."""
    try:
        import numpy as np

        arr = np.asarray(value)
        if arr.ndim == 0:
            return f"{arr.item()!r}"
        bad = arr.ravel()
        return f"array of shape {arr.shape} (first values {bad[:3].tolist()})"
    except Exception:  # pragma: no cover - repr of an exotic object
        return repr(value)
