"""Manufacturing and assembly errors of the stage (SPEC section 5), for both clearance paths.

:class:`Deviations` holds one batch of errors.  A per-pin error is ``(S, z_p)``
(pin i = column i), a per-tooth error ``(S, z_c)`` (tooth k = column k - 1), a
common error ``()`` or ``(S,)``.  Signs (SPEC section 0 and 5): a larger pin,
an outward pin, a clockwise pin or tooth are positive; the housing offset is a
vector fixed to the housing (it turns clockwise by psi with the pins); the
eccentricity error and the tangential shift of the disc centre are fixed to the
crank.

* :func:`first_order_gap` is the closed form: the change e_j of the normal gap
  at every pin (+ = more clearance), added to the `consistent` g0.
* :func:`exact_arguments` turns the same errors into geometry for
  :func:`topomod.model.exact.exact_clearance`: moved pin centres and radii, a moved disc
  centre, every tooth turned by its pitch error, the profile size as each tooth's
  equidistant and the profile shift as the shift modification.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from . import mesh
from .batch import column
from .errors import ModelInputError
from .params import Gear, Modification

__all__ = ["Deviations", "tooth_of_pin", "first_order_gap", "exact_arguments"]


@dataclass(frozen=True, kw_only=True)
class Deviations:
    """One batch of manufacturing and assembly errors; every field defaults to zero."""

    pin_radius: ArrayLike = 0.0
    """Pin radius error delta-r_j, larger + [mm]; per pin ``(S, z_p)`` or common."""
    pin_radial: ArrayLike = 0.0
    """Pin radial position error delta-R_j, outward + [mm]."""
    pin_angular: ArrayLike = 0.0
    """Pin angular position error delta-theta_j, clockwise + [rad]."""
    housing_offset_x: ArrayLike = 0.0
    """Housing (pin-ring) centre offset d, x in the housing frame (the crank frame at psi = 0) [mm]."""
    housing_offset_y: ArrayLike = 0.0
    """Housing centre offset d, y [mm]."""
    eccentricity: ArrayLike = 0.0
    """Eccentricity error delta-a [mm]."""
    disc_shift: ArrayLike = 0.0
    """Shift d_t of the disc centre along +x, fixed to the crank (crank phase error) [mm]."""
    profile_size: ArrayLike = 0.0
    """Equidistant (size) error of the ground profile delta-e, + removes material [mm]; per tooth ``(S, z_c)``
    (each tooth its own size) or common."""
    profile_shift: ArrayLike = 0.0
    """Shift error of the ground profile delta-s, - removes material [mm]."""
    tooth_pitch: ArrayLike = 0.0
    """Tooth pitch error gamma_k, tooth turned clockwise + [rad]; per tooth ``(S, z_c)`` or common."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = np.asarray(getattr(self, f.name), float)
            if value.ndim > 2 or not np.all(np.isfinite(value)):
                raise ModelInputError(f"deviation {f.name} must be finite with at most 2 dimensions "
                                      f"(samples, pins or teeth), got shape {value.shape}")
            object.__setattr__(self, f.name, value)


def _per(value, count: int, name: str) -> np.ndarray:
    """A per-pin / per-tooth field as ``(..., count)``: a common value gets a trailing axis."""
    value = np.asarray(value, float)
    if value.ndim == 2:
        if value.shape[1] != count:
            raise ModelInputError(f"deviation {name} has {value.shape[1]} columns; expected {count}")
        return value
    return value[..., None] if value.ndim == 1 else value


def tooth_of_pin(gear: Gear, phase) -> np.ndarray:
    """Index k - 1 (0 ... z_c - 1) of the tooth that pin i meets at crank phase psi, ``(z_p,)`` or ``(S, z_p)``.

    Pin i touches the profile at t_i = -2*pi*i*z_c/z_p + psi (SPEC section 0); tooth k spans
    t in [2*pi*(k - 1), 2*pi*k).
    """
    t = -2.0 * np.pi * np.arange(gear.pins) * gear.teeth / gear.pins + column(phase)
    return np.mod(np.floor(t / (2.0 * np.pi) + 1e-12), gear.teeth).astype(int)


def _housing_vector(dev: Deviations, phase):
    """The housing offset in the crank frame: turned clockwise by psi."""
    psi = np.asarray(phase, float)
    c, s = np.cos(psi), np.sin(psi)
    dx, dy = dev.housing_offset_x, dev.housing_offset_y
    return dx * c + dy * s, -dx * s + dy * c


def _tooth_error(gear: Gear, value, phase, name: str) -> np.ndarray:
    """The per-tooth error ``value`` (``name``) of the tooth each pin meets, ``(..., z_p)``."""
    gamma = _per(value, gear.teeth, name)
    if gamma.ndim < 2 or gamma.shape[-1] == 1:  # common to all teeth
        return gamma
    idx = tooth_of_pin(gear, phase)
    idx = np.broadcast_to(idx, np.broadcast_shapes(idx.shape, gamma.shape[:-1] + (gear.pins,)))
    return np.take_along_axis(np.broadcast_to(gamma, idx.shape[:-1] + gamma.shape[-1:]), idx, axis=-1)


def first_order_gap(gear: Gear, dev: Deviations, phase=0.0) -> np.ndarray:
    """Change e_j of the normal gap of every pin to first order, + = more clearance [mm] (SPEC section 5).

    Returns ``batch + (z_p,)``; add it to the `consistent` gap before take-up.
    """
    phi = mesh.mesh_angles(gear.pins, phase)
    k1 = column(gear.k1)
    root_s = np.sqrt(mesh.shape_factor(gear.k1, phi))
    arm = mesh.force_arm(gear, phi, root_s=root_s)
    # unit normal at the contact, from the disc into the pin: (C - P)/(r_p sqrt S), P the pitch point
    nx = np.sin(phi) / root_s
    ny = (np.cos(phi) - k1) / root_s
    hx, hy = _housing_vector(dev, phase)
    e = (-_per(dev.pin_radius, gear.pins, "pin_radius")
         + _per(dev.pin_radial, gear.pins, "pin_radial") * (1.0 - k1 * np.cos(phi)) / root_s
         + _per(dev.pin_angular, gear.pins, "pin_angular") * gear.pins / gear.teeth * arm
         + column(hx) * nx + column(hy) * ny
         + column(dev.eccentricity) * (k1 - np.cos(phi)) / root_s
         - column(dev.disc_shift) / column(gear.pitch_radius) * arm
         + _tooth_error(gear, dev.profile_size, phase, "profile_size")
         - column(dev.profile_shift) * (1.0 - k1 * np.cos(phi)) / root_s
         - _tooth_error(gear, dev.tooth_pitch, phase, "tooth_pitch") * arm)
    return e


def exact_arguments(gear: Gear, mod: Modification, dev: Deviations, phase=0.0):
    """The errors as geometry: (modification with the profile shift error, keyword arguments of exact_clearance).

    Pin radial and angular errors and the housing offset move the pin centres in
    the crank frame; the eccentricity error moves the pin ring by -delta-a along y
    (equivalently O_c by +delta-a), the disc shift moves O_c along +x; a tooth pitch
    error turns its tooth about O_c (``tooth_rotation``: each pin is measured against
    the two teeth around its tooth space, each turned by its own error; docs/model.md
    section 6.2); the profile size error adds to the equidistant of each tooth
    (``tooth_equidistant``: exact_clearance adds a size common to all teeth to the
    modification, and closes every tooth on its own where the sizes differ).
    """
    phi = mesh.mesh_angles(gear.pins, phase)
    radial = _per(dev.pin_radial, gear.pins, "pin_radial")
    tangential = _per(dev.pin_angular, gear.pins, "pin_angular") * column(gear.pin_circle_radius)
    hx, hy = _housing_vector(dev, phase)
    pin_dx = radial * np.sin(phi) + tangential * np.cos(phi) + column(hx)
    pin_dy = radial * np.cos(phi) - tangential * np.sin(phi) + column(hy) - column(dev.eccentricity)
    as_ground = dataclasses.replace(mod, shift=mod.shift + dev.profile_shift)
    kwargs = dict(pin_dx=pin_dx, pin_dy=pin_dy, pin_radius_delta=_per(dev.pin_radius, gear.pins, "pin_radius"),
                  disc_dx=dev.disc_shift, disc_dy=0.0,
                  tooth_rotation=_per(dev.tooth_pitch, gear.teeth, "tooth_pitch"),
                  tooth_equidistant=_per(dev.profile_size, gear.teeth, "profile_size"))
    return as_ground, kwargs
