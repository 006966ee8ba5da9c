"""Pin positions, mesh angles, force arms and flank numbering at a crank phase (SPEC section 0).

Frame: disc centre O_c at the origin, eccentric direction +y, pin-wheel centre
O_p = (0, -a).  Angles are clockwise seen from +z.  Pin i sits at
O_p + r_p*(sin phi_i, cos phi_i), phi_i = 2*pi*i/z_p + psi.
"""

from __future__ import annotations

import numpy as np

from .batch import column
from .params import Gear

__all__ = ["FLANK_TOL", "mesh_angles", "shape_factor", "force_arm", "flank_of", "pin_centres", "phase_grid"]

#: A pin closer than this to the root or tip (phi mod pi) meshes with neither flank [rad].
FLANK_TOL = 1e-12


def mesh_angles(pins: int, phase=0.0) -> np.ndarray:
    """Mesh angle phi_i = 2*pi*i/z_p + psi of every pin [rad].

    Returns shape ``(z_p,)`` for a scalar phase, ``(S, z_p)`` for phases ``(S,)``.
    """
    return 2.0 * np.pi * np.arange(pins) / pins + column(phase)


def shape_factor(k1, phi) -> np.ndarray:
    """S(phi) = 1 + K1^2 - 2*K1*cos(phi) [-]; ``k1`` ``()`` or ``(S,)``, ``phi`` ``(..., z_p)``."""
    k1 = column(k1)
    return 1.0 + k1**2 - 2.0 * k1 * np.cos(phi)


def force_arm(gear: Gear, phi, *, root_s=None) -> np.ndarray:
    """Signed force arm l = r'_c*sin(phi)/sqrt(S) about O_c [mm], shape of ``phi`` broadcast with the batch.

    ``root_s`` is sqrt(S(phi)) when the caller has it already (the same numbers, computed once).
    """
    if root_s is None:
        root_s = np.sqrt(shape_factor(gear.k1, phi))
    return column(gear.pitch_radius) * np.sin(phi) / root_s


def flank_of(phi) -> np.ndarray:
    """+1 for a right-flank pin, -1 for a left-flank pin, 0 at root or tip (SPEC section 0)."""
    m = np.mod(phi, 2.0 * np.pi)
    right = (m > FLANK_TOL) & (m < np.pi - FLANK_TOL)
    left = (m > np.pi + FLANK_TOL) & (m < 2.0 * np.pi - FLANK_TOL)
    return right.astype(np.int8) - left.astype(np.int8)


def pin_centres(gear: Gear, phase=0.0):
    """Pin centres (x, y) in the crank frame [mm], each ``(z_p,)`` or ``(S, z_p)``."""
    phi = mesh_angles(gear.pins, phase)
    rp, a = column(gear.pin_circle_radius), column(gear.eccentricity)
    return rp * np.sin(phi), rp * np.cos(phi) - a


def phase_grid(pins: int, count: int) -> np.ndarray:
    """``count`` crank phases equally spaced over one mesh period [0, 2*pi/z_p) [rad]."""
    return 2.0 * np.pi / pins * np.arange(count) / count
