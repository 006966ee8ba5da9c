"""Observation model of profile traces: the normal deviation of a ground, misaligned disc from the standard profile.

A trace point names a tooth k, a flank f (+1 right, -1 left) and the mesh angle phi
(0 root ... pi tip, mirrored on the left flank, SPEC section 0) of a point of the
*standard* profile; the measured value is the distance, along the outward normal
of the standard profile at that point, to the ground surface (ISO sign: + excess
material).  The ground surface is the modified profile of SPEC section 2 (per-flank
rotation Delta-delta, relief Delta-r_rp(phi), equidistant and shift), turned
clockwise by the alignment angle alpha of the disc on the machine and moved by its
mounting eccentricity (e_x, e_y).

:func:`profile_deviation` is exact: it intersects the normal line with the
transformed modified flank by a 2-D Newton iteration on (s, tau) (distance along
the normal, profile parameter) for every sample and point at once, and near the tip
keeps the inner envelope of the two overlapping flanks (the smaller s).  The root
closing segment is not modelled (points within Delta-delta of the root axis).
:func:`first_order_deviation` is the linearisation of the issue: -Delta-delta |l|
- Delta-r_rp(phi) on both flanks, +alpha |l| on the right flank and -alpha |l| on the
left, + e . n; it misses up to about 1 um near the tip, where the rotation slides
the steep relief along the flank.
"""

from __future__ import annotations

import numpy as np

from topomod.model.mesh import force_arm
from topomod.model.params import Gear, Modification
from topomod.model.profile import curve, gear_columns
from topomod.model.relief import fit_relief, relief_offset

__all__ = ["profile_parameter", "standard_point", "profile_deviation", "first_order_deviation"]

#: Newton on (s, tau) stops when every step in s is below this [mm] (quadratic convergence).
NEWTON_TOL = 1e-9
#: Points beyond this mesh angle are also intersected with the other flank of their tooth [rad]:
#: the per-flank rotation makes the flanks overlap within about 2*rotation*r of the tip.
TIP_ZONE = 0.75 * np.pi


def _c(x):
    """A sample parameter ``()`` or ``(S,)`` as a column against points ``(n,)``."""
    x = np.asarray(x, float)
    return x[:, None] if x.ndim == 1 else x


def profile_parameter(tooth, flank, phi) -> np.ndarray:
    """Profile parameter t of (tooth k, flank, phi): 2 pi (k-1) + phi on the right, + 2 pi - phi on the left."""
    tooth, flank, phi = (np.asarray(v) for v in (tooth, flank, phi))
    return 2.0 * np.pi * (tooth - 1) + np.where(flank > 0, phi, 2.0 * np.pi - phi)


def standard_point(gear: Gear, t):
    """Point and outward unit normal of the standard profile at ``t`` [mm]."""
    x, y, dx, dy = curve(t, offset=_c(gear.pin_radius), derivatives=1, **gear_columns(gear))
    norm = np.hypot(dx, dy)
    return x, y, dy / norm, -dx / norm  # t runs clockwise: the tangent turned clockwise points out


def _flank_point(gear: Gear, mod: Modification, t, flank, shape, turn):
    """Modified flank point at parameter t, turned clockwise by ``turn``, and its derivative in t."""
    m = np.mod(t, 2.0 * np.pi)
    phi_right = np.where(flank > 0, m, 2.0 * np.pi - m)
    phi_right = np.clip(phi_right, 0.0, np.pi)
    if shape is None:
        d0, d1 = 0.0, 0.0
    else:
        d0, d1, _ = relief_offset(phi_right, shape, derivatives=True)
        d1 = np.where(flank > 0, d1, -d1)  # d/dt of the mirrored relief on the left flank
    offset = _c(gear.pin_radius + mod.equidistant) + d0
    x, y, dx, dy = curve(t, offset=offset, d_offset=d1, rotation=flank * _c(mod.rotation), derivatives=1,
                         **gear_columns(gear, _c(mod.shift)))
    c, s = np.cos(turn), np.sin(turn)
    return x * c + y * s, -x * s + y * c, dx * c + dy * s, -dx * s + dy * c


def _intersect(gear, mod, shape, px, py, nx, ny, t0, flank, turn, ex, ey, iterations=12):
    """Solve P + s n = R(turn) M(tau) + e for (s, tau) by Newton; returns s (NaN where it fails)."""
    s = np.zeros(np.broadcast_shapes(np.shape(px), np.shape(turn), np.shape(ex)))
    tau = np.broadcast_to(t0, s.shape).astype(float).copy()
    for _ in range(iterations):
        mx, my, dmx, dmy = _flank_point(gear, mod, tau, flank, shape, turn)
        rx, ry = px + s * nx - (mx + ex), py + s * ny - (my + ey)
        # Jacobian columns: d/ds = n, d/dtau = -M'
        det = nx * (-dmy) - ny * (-dmx)
        ds = -(rx * (-dmy) - ry * (-dmx)) / det
        dtau = -(nx * ry - ny * rx) / det
        s, tau = s + ds, tau + dtau
        if np.all(np.abs(ds) < NEWTON_TOL):  # quadratic: the error left is ~ds^2/curvature scale
            break
    ok = np.isfinite(s) & (np.abs(tau - t0) < 0.5)
    return np.where(ok, s, np.nan)


def profile_deviation(gear: Gear, mod: Modification, tooth, flank, phi, *, alignment=0.0, offset_x=0.0,
                      offset_y=0.0) -> np.ndarray:
    """Exact normal deviation [mm] of the ground disc from the standard profile, ISO sign.

    Parameters
    ----------
    tooth, flank, phi : arrays ``(n,)``
        Trace points (tooth 1..z_c, flank +1/-1, mesh angle 0..pi root..tip).
    mod, alignment, offset_x, offset_y
        Modification fields and the alignment angle alpha (clockwise +) [rad] and mounting
        eccentricity [mm] of the disc, each ``()`` or ``(S,)``.

    Returns ``(n,)`` or ``(S, n)``.
    """
    flank = np.asarray(flank)
    phi = np.asarray(phi, float)
    tooth = np.asarray(tooth)
    t = profile_parameter(tooth, flank, phi)
    px, py, nx, ny = standard_point(gear, t)
    shape = None if mod.relief is None else fit_relief(mod.relief)
    turn, ex, ey = _c(alignment), _c(offset_x), _c(offset_y)
    own = _intersect(gear, mod, shape, px, py, nx, ny, t, flank, turn, ex, ey)
    # near the tip the two flanks of a tooth overlap (rotation): the surface is the inner envelope
    near = np.flatnonzero(phi > TIP_ZONE)
    if near.size:
        tip = 2.0 * np.pi * (tooth[near] - 1) + np.pi
        other = _intersect(gear, mod, shape, px[near], py[near], nx[near], ny[near], 2.0 * tip - t[near],
                           -flank[near], turn, ex, ey)
        mine = own[..., near]
        other = np.where(np.abs(other - mine) < 0.5, other, np.nan)
        own = own.copy()
        own[..., near] = np.fmin(mine, other)
    return own


def first_order_deviation(gear: Gear, mod: Modification, tooth, flank, phi, *, alignment=0.0, offset_x=0.0,
                          offset_y=0.0) -> np.ndarray:
    """Linearised deviation [mm]: -Dd|l| - Dr_rp(phi) - Dr_eq + f alpha |l| + (e_x, e_y).n, shape as exact."""
    flank, phi = np.asarray(flank), np.asarray(phi, float)
    t = profile_parameter(tooth, flank, phi)
    _, _, nx, ny = standard_point(gear, t)
    lever = np.abs(force_arm(gear, phi))
    shape = None if mod.relief is None else fit_relief(mod.relief)
    relief = 0.0 if shape is None else relief_offset(np.broadcast_to(phi, np.shape(lever)), shape)
    shift_term = _c(mod.shift) * (1.0 - _c(gear.k1) * np.cos(phi)) / np.sqrt(
        1.0 + _c(gear.k1) ** 2 - 2.0 * _c(gear.k1) * np.cos(phi))
    return (-_c(mod.rotation) * lever - relief - _c(mod.equidistant) + shift_term
            + flank * _c(alignment) * lever + _c(offset_x) * nx + _c(offset_y) * ny)
