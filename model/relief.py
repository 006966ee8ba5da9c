"""Topological tip/root relief Delta-r_rp(phi) of SPEC section 2.

On the right flank (phi in [0, pi]) the relief is zero on the closed working
segment [phi1, phi2] and a two-term exponential outside it; the left flank is
the mirror, Delta-r_rp(2*pi - phi).  Each side is stored as
``c0 + M1*exp(kappa*(phi - pi)) + M2*exp(-kappa*phi)`` so that no exponential
overflows for any kappa: the seed's coefficients are m1 = M1*exp(-kappa*pi),
m2 = M2.

Fits (registry ``RELIEF_FITS``):

* ``lsq`` (the seed's): least squares of m1*e^(kappa phi) + m2*e^(-kappa phi) to
  mu1 at 0, zero at phi1 and phi2, mu2 at pi.  Leaves a step at the limits (E7).
* ``endpoints``: the same form exact through mu1 and mu2.
* ``continuous``: mu1*(e^(kappa(phi1-phi)) - 1)/(e^(kappa phi1) - 1) below phi1,
  mu2*(e^(kappa(phi-phi2)) - 1)/(e^(kappa(pi-phi2)) - 1) above phi2: zero at the
  limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .batch import column
from .errors import choose

__all__ = ["ReliefShape", "RELIEF_FITS", "fit_relief", "relief_offset", "SEGMENT_TOL"]

#: Tolerance of the working-segment test [rad] (SPEC section 2).
SEGMENT_TOL = 1e-12


@dataclass(frozen=True)
class ReliefShape:
    """Coefficients of a fitted relief; every field broadcasts over the sample axis ``(S,)``."""

    phi1: np.ndarray
    """Start of the working segment [rad]."""
    phi2: np.ndarray
    """End of the working segment [rad]."""
    kappa: np.ndarray
    """Exponent [1/rad]."""
    root: tuple
    """(c0, M1, M2) below phi1 [mm]."""
    tip: tuple
    """(c0, M1, M2) above phi2 [mm]."""
    single_form: bool
    """True when one m1*e^(kappa phi) + m2*e^(-kappa phi) serves both sides (lsq, endpoints)."""

    @property
    def m1(self) -> np.ndarray:
        """Seed coefficient m1 of e^(kappa phi); NaN for the continuous fit [mm]."""
        value = self.tip[1] * np.exp(-self.kappa * np.pi)
        return value if self.single_form else np.full(np.shape(value), np.nan)

    @property
    def m2(self) -> np.ndarray:
        """Seed coefficient m2 of e^(-kappa phi); NaN for the continuous fit [mm]."""
        value = self.tip[2] * np.ones_like(self.kappa)
        return value if self.single_form else np.full(np.shape(value), np.nan)


def _basis(phi, kappa):
    """The scaled basis e^(kappa(phi - pi)), e^(-kappa phi)."""
    return np.exp(kappa * (phi - np.pi)), np.exp(-kappa * phi)


def _two_term(kappa, points, values):
    """Least squares of (M1, M2) to values at the given points; 2x2 normal equations on the batch."""
    cols = [_basis(p, kappa) for p in points]
    a11 = sum(u * u for u, _ in cols)
    a12 = sum(u * v for u, v in cols)
    a22 = sum(v * v for _, v in cols)
    b1 = sum(u * y for (u, _), y in zip(cols, values))
    b2 = sum(v * y for (_, v), y in zip(cols, values))
    det = a11 * a22 - a12 * a12
    big1 = (a22 * b1 - a12 * b2) / det
    big2 = (a11 * b2 - a12 * b1) / det
    zero = np.zeros_like(big1)
    return (zero, big1, big2), (zero, big1, big2)


# Every fit takes the plain arrays phi1, phi2 [rad], mu1, mu2 [mm], kappa [1/rad] (each ``()`` or ``(S,)``)
# and returns the (c0, M1, M2) of the root side and of the tip side.

def _fit_lsq(phi1, phi2, mu1, mu2, kappa):
    zero = np.zeros_like(mu1)
    return _two_term(kappa, (0.0, phi1, phi2, np.pi), (mu1, zero, zero, mu2))


def _fit_endpoints(phi1, phi2, mu1, mu2, kappa):
    return _two_term(kappa, (0.0, np.pi), (mu1, mu2))


def _fit_continuous(phi1, phi2, mu1, mu2, kappa):
    e1 = np.exp(-kappa * phi1)
    e2 = np.exp(-kappa * (np.pi - phi2))
    zero = np.zeros_like(e1 * mu1)
    root = (-mu1 * e1 / (1.0 - e1), zero, mu1 / (1.0 - e1) + zero)
    tip = (-mu2 * e2 / (1.0 - e2), mu2 / (1.0 - e2) + zero, zero)
    return root, tip


#: Relief fits by name (SPEC section 2); drives the error message of unknown names.
RELIEF_FITS = {"lsq": _fit_lsq, "endpoints": _fit_endpoints, "continuous": _fit_continuous}


def fit_relief(relief) -> ReliefShape:
    """Coefficients of the relief of SPEC section 2 for the whole batch.

    Parameters
    ----------
    relief : topomod.model.params.Relief
        mu1, mu2, kappa, phi1, phi2, each ``()`` or ``(S,)``; its ``fit`` names the entry of
        ``RELIEF_FITS`` (this module is below params.py, which validates the name against it).
    """
    phi1, phi2 = relief.working_segment
    root, tip = choose(relief.fit, RELIEF_FITS, "fit")(phi1, phi2, relief.root_clearance, relief.tip_clearance,
                                                      relief.exponent)
    return ReliefShape(phi1=np.asarray(phi1), phi2=np.asarray(phi2), kappa=np.asarray(relief.exponent),
                       root=root, tip=tip, single_form=relief.fit != "continuous")


def relief_offset(phi, shape: ReliefShape | None, *, derivatives: bool = False):
    """Relief Delta-r_rp(phi) on the right flank, phi in [0, pi] [mm].

    Parameters
    ----------
    phi : array ``(P,)`` or ``(S, P)``
        Mesh angles on the right flank [rad], the points on the last axis; the
        caller mirrors left-flank angles.
    shape : ReliefShape or None
        Fitted relief with fields ``()`` or ``(S,)`` (taken as columns against
        the points); None means no relief (zero).
    derivatives : bool
        Also return the first and second derivative in phi [mm/rad, mm/rad^2].
    """
    phi = np.asarray(phi, dtype=float)
    if shape is None:
        zero = np.zeros_like(phi)
        return (zero, zero, zero) if derivatives else zero

    kappa, phi1, phi2 = column(shape.kappa), column(shape.phi1), column(shape.phi2)
    up, down = _basis(phi, kappa)
    inside = (phi >= phi1 - SEGMENT_TOL) & (phi <= phi2 + SEGMENT_TOL)
    below = phi < phi1 - SEGMENT_TOL
    out = []
    for order in (0, 1, 2) if derivatives else (0,):
        parts = []
        for c0, big1, big2 in (shape.root, shape.tip):
            value = column(big1) * kappa**order * up + column(big2) * (-kappa) ** order * down
            if order == 0:
                value = value + column(c0)
            parts.append(value)
        out.append(np.where(inside, 0.0, np.where(below, parts[0], parts[1])))
    return tuple(out) if derivatives else out[0]
