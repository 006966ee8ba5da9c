"""Standard, theoretical and modified tooth profile of the cycloid disc, and its curvature (SPEC sections 1-2).

Parametric form in the disc frame (profile parameter t, mesh angle phi = t mod 2*pi):

x = [R - d*S^(-1/2)]*sin((1 - i_H)t - dd) + [a - K*d*S^(-1/2)]*sin(i_H t + dd)
y = [R - d*S^(-1/2)]*cos((1 - i_H)t - dd) - [a - K*d*S^(-1/2)]*cos(i_H t + dd)

with R = r_p + Delta-r_p, K = K1' computed from R, d = r_rp + Delta-r_rp(phi)
(equidistant plus relief) and dd = +Delta-delta*sgn(sin t) the per-flank rotation.
The theoretical profile (pin-centre path) has d = 0.  :func:`curve` returns the
point and its first two derivatives in t for any offset function, which the
exact clearance path needs.
"""

from __future__ import annotations

import numpy as np

from .batch import column
from .params import K1_DEFINITIONS, Gear, Modification
from .relief import fit_relief, relief_offset

__all__ = ["curve", "standard_profile", "theoretical_profile", "modified_profile", "curvature_radius",
           "curvature_radius_numeric", "curvature_radius_columns", "flank_offset", "gear_columns"]


def curve(t, *, radius, eccentricity, k1, ratio, offset, d_offset=0.0, dd_offset=0.0, rotation=0.0,
          derivatives: int = 0):
    """Point (x, y) of the profile family and, optionally, its derivatives in t.

    Every argument broadcasts against ``t`` (shape ``batch + (P,)``); batch
    parameters must already be columns.  ``offset`` is d(t) [mm] with its
    derivatives ``d_offset``, ``dd_offset``; ``rotation`` is the per-point
    rotation dd [rad] (constant on each flank).

    Returns ``(x, y)``, or ``(x, y, x', y')`` or ``(x, y, x', y', x'', y'')`` [mm, mm/rad, mm/rad^2].
    """
    cos_t = np.cos(t)
    s = 1.0 + k1 * k1 - 2.0 * k1 * cos_t
    q = 1.0 / np.sqrt(s)
    w = offset * q
    alpha = (1.0 - ratio) * t - rotation
    theta = ratio * t + rotation
    big_a = radius - w
    big_b = eccentricity - k1 * w
    sa, ca, st, ct = np.sin(alpha), np.cos(alpha), np.sin(theta), np.cos(theta)
    x = big_a * sa + big_b * st
    y = big_a * ca - big_b * ct
    if derivatives == 0:
        return x, y
    p = 1.0 - ratio
    ds = 2.0 * k1 * np.sin(t)
    q3 = q * q * q
    dq = -0.5 * q3 * ds
    dw = d_offset * q + offset * dq
    da, db = -dw, -k1 * dw
    dx = da * sa + big_a * p * ca + db * st + big_b * ratio * ct
    dy = da * ca - big_a * p * sa - db * ct + big_b * ratio * st
    if derivatives == 1:
        return x, y, dx, dy
    dds = 2.0 * k1 * cos_t
    ddq = 0.75 * q3 * q * q * ds * ds - 0.5 * q3 * dds
    ddw = dd_offset * q + 2.0 * d_offset * dq + offset * ddq
    dda, ddb = -ddw, -k1 * ddw
    ddx = (dda * sa + 2.0 * da * p * ca - big_a * p**2 * sa
           + ddb * st + 2.0 * db * ratio * ct - big_b * ratio**2 * st)
    ddy = (dda * ca - 2.0 * da * p * sa - big_a * p**2 * ca
           - ddb * ct + 2.0 * db * ratio * st + big_b * ratio**2 * ct)
    return x, y, dx, dy, ddx, ddy


def gear_columns(gear: Gear, shift=0.0):
    """Generating-motion parameters of :func:`curve` for a gear (batch fields as columns), shift Delta-r_p [mm]."""
    radius = column(gear.pin_circle_radius + shift)
    k1 = column(K1_DEFINITIONS[gear.k1_definition](gear.eccentricity, gear.pins, gear.teeth,
                                                   gear.pin_circle_radius + shift))
    return dict(radius=radius, eccentricity=column(gear.eccentricity), k1=k1, ratio=gear.ratio)


def theoretical_profile(gear: Gear, t):
    """Pin-centre path (r_rp = 0) at profile parameters ``t`` (``(P,)`` or ``batch + (P,)``) [mm]."""
    return curve(np.asarray(t, float), offset=0.0, **gear_columns(gear))


def standard_profile(gear: Gear, t):
    """Unmodified actual profile (offset r_rp) at profile parameters ``t`` [mm]."""
    return curve(np.asarray(t, float), offset=column(gear.pin_radius), **gear_columns(gear))


def flank_offset(gear: Gear, mod: Modification, phi_right, *, derivatives: bool = False):
    """Offset d = r_rp + Delta-r_rp + relief at right-flank mesh angles ``phi_right`` in [0, pi] [mm].

    With ``derivatives`` also d' and d'' in phi (same sign convention: the caller
    flips d' for the left flank, where phi_right = 2*pi - phi).
    """
    shape = None if mod.relief is None else fit_relief(mod.relief)
    base = column(gear.pin_radius + mod.equidistant)
    if derivatives:
        r0, r1, r2 = relief_offset(phi_right, shape, derivatives=True)
        return base + r0, r1, r2
    return base + relief_offset(phi_right, shape)


def modified_profile(gear: Gear, mod: Modification, t):
    """Modified actual profile at profile parameters ``t`` (``(P,)`` or ``batch + (P,)``) [mm].

    The pieces are evaluated as formulas, without closing gaps or cutting the
    tip overlap (see :mod:`topomod.model.exact` for the closed profile).
    """
    t = np.asarray(t, float)
    m = np.mod(t, 2.0 * np.pi)
    left = m > np.pi
    phi_right = np.where(left, 2.0 * np.pi - m, m)
    offset = flank_offset(gear, mod, phi_right)
    rotation = column(mod.rotation) * np.sign(np.sin(t))
    return curve(t, offset=offset, rotation=rotation, **gear_columns(gear, column(mod.shift)))


def curvature_radius(gear: Gear, phi) -> np.ndarray:
    """Curvature radius of the standard actual profile, + concave, - convex [mm] (SPEC section 1).

    ``phi`` ``(P,)`` or ``(S, P)``: the points on the last axis, batch parameters as columns.

    rho = r_p*S^(3/2) / [K1(1 + z_p) cos(phi) - (1 + z_p K1^2)] + r_rp, derived for the consistent
    K1 = a z_p/r_p.  Under the seed's reading K1 = a z_c/r_p (E1) that formula is not the curvature
    of the profile actually drawn (it differs by up to 0.03 1/mm, and changes sign at phi0), so
    the curvature then comes from the parametric derivatives (:func:`curvature_radius_numeric`).
    The arithmetic is :func:`curvature_radius_columns` on the gear's fields.
    """
    return curvature_radius_columns(phi, **_standard_columns(gear))


def curvature_radius_numeric(gear: Gear, t) -> np.ndarray:
    """Signed curvature radius of the standard profile from its parametric derivatives [mm].

    Concave (seen from outside the disc) is positive; used as the independent
    oracle of :func:`curvature_radius` (SPEC V4), compared as 1/rho.
    """
    return _curvature_radius_parametric(np.asarray(t, float), **_standard_columns(gear))


def _standard_columns(gear: Gear) -> dict:
    """The fields of ``gear`` the standard profile needs, batch fields as columns ``()`` or ``(S, 1)``."""
    return dict(pins=gear.pins, teeth=gear.teeth, pin_circle_radius=column(gear.pin_circle_radius),
                pin_radius=column(gear.pin_radius), eccentricity=column(gear.eccentricity),
                k1_definition=gear.k1_definition)


def curvature_radius_columns(phi, *, pins: int, teeth: int, pin_circle_radius, pin_radius, eccentricity,
                             k1_definition: str = "a*zp/rp") -> np.ndarray:
    """:func:`curvature_radius` on plain arrays: the batch-native core, for callers with flattened batches [mm].

    ``phi`` ``(..., P)`` [rad]; ``pin_circle_radius``, ``pin_radius``, ``eccentricity`` [mm] broadcast
    against it (``()``, or columns ``(n, 1)``); ``k1_definition`` a key of ``K1_DEFINITIONS``.
    Returns the shape of ``phi`` broadcast with the parameters.
    """
    if k1_definition != "a*zp/rp":
        return _curvature_radius_parametric(phi, pins=pins, teeth=teeth, pin_circle_radius=pin_circle_radius,
                                            pin_radius=pin_radius, eccentricity=eccentricity,
                                            k1_definition=k1_definition)
    k1 = K1_DEFINITIONS[k1_definition](eccentricity, pins, teeth, pin_circle_radius)
    cos = np.cos(phi)  # once: the load's stress takes it on every pin of every sample
    s = 1.0 + k1**2 - 2.0 * k1 * cos
    return pin_circle_radius * s * np.sqrt(s) / (k1 * (1 + pins) * cos - (1 + pins * k1**2)) + pin_radius


def _curvature_radius_parametric(t, *, pins, teeth, pin_circle_radius, pin_radius, eccentricity, k1_definition):
    """Signed curvature radius -|P'|^3/(P' x P'') of the standard profile at ``t`` ``(..., P)`` [mm]."""
    k1 = K1_DEFINITIONS[k1_definition](eccentricity, pins, teeth, pin_circle_radius)
    x, y, dx, dy, ddx, ddy = curve(t, radius=pin_circle_radius, eccentricity=eccentricity, k1=k1, ratio=pins / teeth,
                                   offset=pin_radius, derivatives=2)
    # t runs clockwise about O_c, so a concave flank (seen from outside) turns negatively in t.
    return -((dx**2 + dy**2) ** 1.5) / (dx * ddy - dy * ddx)
