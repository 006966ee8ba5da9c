"""Parameter dataclasses of the cycloid-pin stage (SPEC section 0).

Every field may be a scalar or an array with a leading sample axis ``(S,)``;
the integer tooth counts are shared by the whole batch.  Internal units: mm,
rad, N, N*mm, MPa.  Derived quantities (K1, i_H, r'_c, phi0) are properties
with one definition each.  Validation happens here, at construction, and
raises :class:`~topomod.model.errors.ModelInputError` or
:class:`~topomod.model.errors.GeometryError` with the parameter, the value and the
valid range.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from .errors import GeometryError, ModelInputError, choose, describe
from .relief import RELIEF_FITS

__all__ = ["Gear", "Material", "PARTS", "Relief", "Modification", "K1_DEFINITIONS", "KAPPA_RANGE", "choose"]  # choose: from model.errors

#: How the curtate coefficient K1 is computed; SPEC E1.  ``a*zp/rp`` is the
#: correct one, ``a*zc/rp`` the seed's reading (the pins stay where they are).
K1_DEFINITIONS: dict[str, Callable[[np.ndarray, int, int, np.ndarray], np.ndarray]] = {
    "a*zp/rp": lambda a, zp, zc, rp: a * zp / rp,
    "a*zc/rp": lambda a, zp, zc, rp: a * zc / rp,
}


def _array(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim > 1:
        raise ModelInputError(f"{name} must be a scalar or a 1-D sample array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f"{name} = {describe(value)} must be finite")
    return arr


def _require(name: str, value: np.ndarray, ok: np.ndarray, allowed: str, error=ModelInputError):
    if not np.all(ok):
        bad = np.asarray(value)[~np.asarray(ok)] if np.ndim(ok) else value
        raise error(f"{name} = {describe(bad)} is out of range; allowed: {allowed}")


@dataclass(frozen=True, kw_only=True)
class Gear:
    """Geometry of the cycloid-pin stage (SPEC section 0)."""

    pins: int
    """Number of pins z_p [-]."""
    teeth: int
    """Number of cycloid teeth z_c = z_p - 1 [-]."""
    pin_circle_radius: ArrayLike
    """Pin-centre circle radius r_p [mm]."""
    pin_radius: ArrayLike
    """Pin radius r_rp [mm]."""
    eccentricity: ArrayLike
    """Eccentricity a [mm]."""
    face_width: ArrayLike
    """Face width b of one disc [mm]."""
    k1_definition: str = "a*zp/rp"
    """Reading of the curtate coefficient: 'a*zp/rp' (correct) or 'a*zc/rp' (seed E1)."""

    def __post_init__(self):
        if isinstance(self.pins, bool) or not isinstance(self.pins, (int, np.integer)) or self.pins < 3:
            raise ModelInputError(f"pins = {self.pins!r} must be an integer >= 3")
        if isinstance(self.teeth, bool) or not isinstance(self.teeth, (int, np.integer)):
            raise ModelInputError(f"teeth = {self.teeth!r} must be an integer")
        if self.teeth != self.pins - 1:
            raise ModelInputError(
                f"teeth = {self.teeth} must equal pins - 1 = {self.pins - 1} (single-tooth-difference cycloid stage)"
            )
        choose(self.k1_definition, K1_DEFINITIONS, "k1")
        for name in ("pin_circle_radius", "pin_radius", "eccentricity", "face_width"):
            arr = _array(name, getattr(self, name))
            _require(name, arr, arr > 0, "> 0 mm")
            object.__setattr__(self, name, arr)
        self.check_geometry()

    # -- derived quantities (one definition each) --------------------------------
    @property
    def k1(self) -> np.ndarray:
        """Curtate coefficient K1 used throughout the model [-] (SPEC E1 switch)."""
        return K1_DEFINITIONS[self.k1_definition](self.eccentricity, self.pins, self.teeth, self.pin_circle_radius)

    @property
    def k1_geometric(self) -> np.ndarray:
        """K1 = a*z_p/r_p of the real gear, whatever the reading [-]."""
        return self.eccentricity * self.pins / self.pin_circle_radius

    @property
    def ratio(self) -> float:
        """Relative ratio pin wheel / cycloid i_H = z_p/z_c [-] (SPEC E4)."""
        return self.pins / self.teeth

    @property
    def pitch_radius(self) -> np.ndarray:
        """Cycloid pitch radius r'_c = a*z_c, the largest force arm [mm]."""
        return self.eccentricity * self.teeth

    @property
    def phi0(self) -> np.ndarray:
        """Mesh angle of the largest force arm, arccos K1 [rad]."""
        return np.arccos(self.k1)

    @property
    def min_convex_radius(self) -> np.ndarray:
        """Smallest convex curvature radius |rho0|min of the theoretical profile [mm] (SPEC section 1)."""
        k1, zp, zc, rp = self.k1, self.pins, self.teeth, self.pin_circle_radius
        interior = rp * np.sqrt(np.clip(27.0 * (1.0 - k1**2) * zc / (zp + 1) ** 3, 0.0, None))
        tip = rp * (1.0 + k1) ** 2 / (zp * k1 + 1.0)
        return np.where(k1 > (zc - 1.0) / (2.0 * zc + 1.0), interior, tip)

    def check_geometry(self) -> None:
        """Refuse K1 >= 1, an undercut of the actual profile, overlapping pins (SPEC section 1)."""
        k1 = self.k1
        _require(f"K1 ({self.k1_definition.replace('a', 'eccentricity').replace('zp', 'pins').replace('zc', 'teeth').replace('rp', 'pin_circle_radius')})",
                 k1, (k1 > 0) & (k1 < 1),
                 "0 < K1 < 1 (a curtate epitrochoid); reduce eccentricity or enlarge pin_circle_radius",
                 GeometryError)
        limit = self.pin_circle_radius * np.sin(np.pi / self.pins)
        if np.any(self.pin_radius >= limit):
            raise GeometryError(
                f"pin_radius = {describe(self.pin_radius)} mm makes neighbouring pins overlap; "
                f"allowed: < r_p*sin(pi/z_p) = {describe(limit)} mm"
            )
        rho_min = self.min_convex_radius
        if np.any(self.pin_radius >= rho_min):
            raise GeometryError(
                f"pin_radius = {describe(self.pin_radius)} mm undercuts the profile; allowed: < smallest convex "
                f"curvature radius of the theoretical profile |rho0|min = {describe(rho_min)} mm"
            )


#: The two bodies of the contact, in the order of the ``pin_*`` and ``disc_*`` fields of :class:`Material`.
PARTS = ("pin", "disc")

#: The relief exponent kappa allowed [1/rad].  Below the lower end the two exponentials exp(+-kappa phi) of the
#: relief fits are numerically one function: their 2x2 fit loses digits as (kappa pi)^-2 (measured on the seed's
#: relief: the lsq and endpoints fits 15 % off their small-kappa limit at 1e-8, within the 5 digits printed from
#: 1e-6 up; NaN at 1e-300; the rate gives ~1e-11 relative at 1e-3).  The seed's is 7.07.
KAPPA_RANGE = (1e-3, 200.0)


@dataclass(frozen=True, kw_only=True)
class Material:
    """Elastic constants of the pins and the disc (SPEC section 3).

    ``youngs_modulus`` and ``poisson_ratio`` are the material of both; ``pin_*`` and ``disc_*`` give one
    part its own constant and take precedence (the fields keep what was given; :meth:`part` gives the
    constants in use).  A part constant that nothing gives is refused.
    """

    youngs_modulus: ArrayLike = None
    """Young's modulus E of pins and disc, unless a part has its own [MPa]."""
    poisson_ratio: ArrayLike = None
    """Poisson's ratio nu of pins and disc, unless a part has its own [-]."""
    pin_youngs_modulus: ArrayLike = None
    """Young's modulus E_p of the pins (None: youngs_modulus) [MPa]."""
    pin_poisson_ratio: ArrayLike = None
    """Poisson's ratio nu_p of the pins (None: poisson_ratio) [-]."""
    disc_youngs_modulus: ArrayLike = None
    """Young's modulus E_d of the disc (None: youngs_modulus) [MPa]."""
    disc_poisson_ratio: ArrayLike = None
    """Poisson's ratio nu_d of the disc (None: poisson_ratio) [-]."""

    def __post_init__(self):
        checks = {"youngs_modulus": (lambda v: v > 0, "> 0 MPa"),
                  "poisson_ratio": (lambda v: (v >= 0) & (v < 0.5), "0 <= nu < 0.5")}
        for quantity, (test, allowed) in checks.items():
            for name in (quantity, *(f"{part}_{quantity}" for part in PARTS)):
                value = getattr(self, name)
                if value is not None:
                    value = _array(name, value)
                    _require(name, value, test(value), allowed)
                    object.__setattr__(self, name, value)
            for part in PARTS:
                name = f"{part}_{quantity}"
                if getattr(self, name) is None and getattr(self, quantity) is None:
                    raise ModelInputError(f"{name} is missing: give {quantity} (both parts) or {name}")

    def part(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(Young's modulus [MPa], Poisson's ratio [-]) in use for the part ``name``, 'pin' or 'disc'."""
        choose(name, dict.fromkeys(PARTS), "part")
        own_e, own_nu = getattr(self, f"{name}_youngs_modulus"), getattr(self, f"{name}_poisson_ratio")
        return (self.youngs_modulus if own_e is None else own_e, self.poisson_ratio if own_nu is None else own_nu)

    @property
    def compliance(self) -> np.ndarray:
        """1/E* = (1 - nu_p^2)/E_p + (1 - nu_d^2)/E_d, the plane-strain compliance of the pair [1/MPa].

        The one definition of the combined modulus E* (Johnson, Contact Mechanics, 1985, ch. 4): for one
        material it is 2(1 - nu^2)/E, bit for bit (x + x = 2x exactly in binary floating point)."""
        return self.part_compliance("pin") + self.part_compliance("disc")

    def part_compliance(self, name: str) -> np.ndarray:
        """(1 - nu^2)/E of the part ``name``, 'pin' or 'disc': its share of :attr:`compliance` [1/MPa]."""
        e, nu = self.part(name)
        return (1.0 - nu**2) / e

    @property
    def pin_share(self) -> np.ndarray:
        """The pins' share k_p/(k_p + k_d) of the compliance [-]: 1/2 for one material, the weight of the pin's
        logarithm in the two-body contact approach (topomod.model.load.contact_approach)."""
        return self.part_compliance("pin") / self.compliance


@dataclass(frozen=True, kw_only=True)
class Relief:
    """Variable equidistant tip/root relief of the topological modification (SPEC section 2)."""

    working_segment: tuple
    """Limits (phi1, phi2) of the working segment, no relief inside [rad]."""
    root_clearance: ArrayLike
    """Relief mu1 at the root, phi = 0 [mm]."""
    tip_clearance: ArrayLike
    """Relief mu2 at the tip, phi = pi [mm]."""
    exponent: ArrayLike
    """Exponent kappa of the two-term relief [1/rad]."""
    fit: str = "lsq"
    """How (m1, m2) follow from mu1, mu2, kappa: 'lsq' (seed), 'endpoints' or 'continuous'."""

    def __post_init__(self):
        choose(self.fit, RELIEF_FITS, "fit")
        try:
            phi1, phi2 = self.working_segment
        except (TypeError, ValueError):
            raise ModelInputError(
                f"working_segment = {self.working_segment!r} must be two angles (phi1, phi2)"
            ) from None
        phi1 = _array("working_segment[0]", phi1)
        phi2 = _array("working_segment[1]", phi2)
        _require("working_segment", np.stack(np.broadcast_arrays(phi1, phi2)),
                 np.broadcast_to((phi1 > 0) & (phi2 < np.pi) & (phi1 < phi2), np.broadcast_shapes(phi1.shape, phi2.shape)),
                 "0 < phi1 < phi2 < pi (0 deg < start < end < 180 deg)")
        object.__setattr__(self, "working_segment", (phi1, phi2))
        for name in ("root_clearance", "tip_clearance"):
            arr = _array(name, getattr(self, name))
            _require(name, arr, arr >= 0, ">= 0 mm")
            object.__setattr__(self, name, arr)
        kappa = _array("exponent", self.exponent)
        low, high = KAPPA_RANGE
        _require("exponent", kappa, (kappa >= low) & (kappa <= high), f"{low:g} <= kappa <= {high:g} per rad")
        object.__setattr__(self, "exponent", kappa)


@dataclass(frozen=True, kw_only=True)
class Modification:
    """Profile modification of the disc (SPEC section 2).  Positive values remove material
    except the shift, where a negative value removes material."""

    rotation: ArrayLike = 0.0
    """Per-flank rotation Delta-delta, >= 0 removes material on both flanks [rad]."""
    equidistant: ArrayLike = 0.0
    """Equidistant modification Delta-r_rp, > 0 removes material [mm]."""
    shift: ArrayLike = 0.0
    """Shift modification Delta-r_p, < 0 removes material [mm]."""
    relief: Relief | None = None
    """Variable tip/root relief, or None."""

    def __post_init__(self):
        rot = _array("rotation", self.rotation)
        _require("rotation", rot, (rot >= 0) & (rot < 0.02), "0 <= rotation < 0.02 rad (68.8 arcmin)")
        object.__setattr__(self, "rotation", rot)
        for name in ("equidistant", "shift"):
            arr = _array(name, getattr(self, name))
            _require(name, arr, np.abs(arr) < 1.0, "|value| < 1 mm")
            object.__setattr__(self, name, arr)
        if self.relief is not None and not isinstance(self.relief, Relief):
            raise ModelInputError(f"relief = {self.relief!r} must be a Relief or None")
