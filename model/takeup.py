"""The result of every clearance model and the take-up of a flank (SPEC sections 2 and 4).

Shared by the closed forms (:mod:`topomod.model.clearance`) and the exact path
(:mod:`topomod.model.exact`), which both import it: the free angle of a sense is
the smallest closing angle over the pins of its flank (a minimum, not a sum: E13).
Per-pin fields have shape ``batch + (z_p,)``, ``batch`` being ``()`` or ``(S,)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["INTERFERENCE_TOL", "Clearance", "flank_minimum"]


#: A dead band above -1e-10 rad (2e-5 arcsec) is round-off of a zero-clearance design, not interference.
INTERFERENCE_TOL = 1e-10


@dataclass(frozen=True)
class Clearance:
    """Clearance of every pin before and after take-up; per-pin arrays ``batch + (z_p,)``."""

    phi: np.ndarray
    """Mesh angle of each pin [rad]."""
    arm: np.ndarray
    """Signed force arm l_i = r'_c sin(phi)/sqrt(S) [mm]."""
    flank: np.ndarray
    """+1 right flank, -1 left flank, 0 root/tip (meshes with neither) [-]."""
    gap: np.ndarray
    """Gap before take-up g0_i, NaN for flank 0 [mm]."""
    closing_angle: np.ndarray
    """Rotation beta_i of the disc, in the pin's closing sense, that closes its gap [rad]."""
    free_angle: np.ndarray
    """Free angle of each sense, ``batch + (2,)``: [theta+ (right flank), theta- (left flank)] [rad]."""
    clearance: np.ndarray
    """Clearance left at each pin after take-up of its flank, Delta_i; NaN for flank 0 [mm]."""
    converged: np.ndarray
    """Per-sample flag of the iterative solve (always True for closed forms), shape ``batch``."""
    model: str
    """Name of the clearance model."""

    @property
    def dead_band(self) -> np.ndarray:
        """theta+ + theta-, mesh only [rad]; negative means interference."""
        return self.free_angle[..., 0] + self.free_angle[..., 1]

    @property
    def interference(self) -> np.ndarray:
        """True where the disc does not fit: dead band below -INTERFERENCE_TOL, or a flank no rotation frees."""
        return ~(self.dead_band >= -INTERFERENCE_TOL)


def flank_minimum(values, flank) -> np.ndarray:
    """Minimum over the pins of each flank, ``batch + (2,)``: [right, left]; inf where a flank has none."""
    return np.stack([np.min(np.where(flank == s, values, np.inf), axis=-1) for s in (1, -1)], axis=-1)
