"""Load distribution among the pins, Li Lixing type (SPEC section 3), and Hertz line contact.

The disc turns rigidly by beta beyond take-up; pin i approaches by
delta_i = l_i*beta = (l_i/r'_c)*delta_max and carries
F_i = F_max*(delta_i - Delta_i)/delta_max where delta_i > Delta_i.  Torque
balance sum F_i*l_i = T_c with delta_max = W_max(F_max) (pin bending taken as
zero, pins in housing grooves) is solved for F_max on the whole batch by a
bracketed Newton iteration in ln F_max with a per-sample convergence flag.

Contact approach W_max (Puttock & Thwaite, CSIRO National Standards Laboratory
Technical Paper 25, 1969, as used by Li Lixing and the seed):
W = [2(1-nu^2)/E]*[F/(pi b)]*[C + ln(16 r_rp |rho| / c^2)], C = 2/3; the
Johnson line-contact form has C = -1.  Half width
c = sqrt((4/pi)*[2(1-nu^2)/E]*(F/b)*R*), 1/R* = 1/r_rp - 1/rho, rho signed
(+ concave).  The seed's constant 4.99e-3 (E9) is offered as ``hertz='seed'``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .errors import ConvergenceWarning, ModelInputError, describe
from .params import Gear, Material, choose

__all__ = ["HERTZ_CONSTANTS", "APPROACHES", "reduced_radius", "half_width", "contact_approach",
           "contact_stress", "LoadResult", "load_distribution"]


def _corrected_c2_per_force(compliance, face_width, r_star):
    """c^2/F for the corrected constant: (4/pi)*[2(1-nu^2)/E]*R*/b [mm^2/N]."""
    return (4.0 / np.pi) * compliance * r_star / face_width


def _seed_c2_per_force(compliance, face_width, r_star):
    """c^2/F for the seed's c = 4.99e-3*sqrt([2(1-nu^2)/E]*(F/b)*2*rho*r/(rho + r)) (E9) [mm^2/N]."""
    return 4.99e-3**2 * compliance * 2.0 * r_star / face_width


#: Constant in the contact half width c (SPEC section 3, E9).
HERTZ_CONSTANTS = {"corrected": _corrected_c2_per_force, "seed": _seed_c2_per_force}

#: Constant C added to ln(16 r_rp rho / c^2) in the approach W_max.
APPROACHES = {"puttock-thwaite": 2.0 / 3.0, "johnson": -1.0}


def reduced_radius(pin_radius, rho) -> np.ndarray:
    """R* with 1/R* = 1/r_rp - 1/rho, rho signed (+ concave, - convex) [mm].

    A flank exactly at the inflection (|rho| infinite) gives R* = r_rp; a concave
    flank that conforms to the pin (rho <= r_rp) is refused.
    """
    rho = np.asarray(rho, dtype=float)
    with np.errstate(divide="ignore"):
        inv = 1.0 / np.asarray(pin_radius, float) - np.where(np.isinf(rho), 0.0, 1.0 / rho)
    if np.any(inv <= 0):
        raise ModelInputError(f"curvature radius rho = {describe(rho)} mm conforms to the pin; "
                              f"allowed: convex, or concave with rho > pin radius")
    return 1.0 / inv


def half_width(force, face_width, material: Material, r_star, hertz: str = "corrected") -> np.ndarray:
    """Half width c of the line contact [mm] for normal force ``force`` [N]."""
    c2f = choose(hertz, HERTZ_CONSTANTS, "hertz")(material.compliance, face_width, r_star)
    return np.sqrt(c2f * force)


def contact_approach(force, face_width, material: Material, pin_radius, rho, *,
                     hertz: str = "corrected", approach: str = "puttock-thwaite") -> np.ndarray:
    """Approach W of pin and disc [mm] at normal force ``force`` [N], rho [mm] signed."""
    const = choose(approach, APPROACHES, "approach")
    r_star = reduced_radius(pin_radius, rho)
    c = half_width(force, face_width, material, r_star, hertz)
    return (material.compliance * force / (np.pi * face_width)
            * (const + np.log(16.0 * pin_radius * np.abs(rho) / c**2)))


def contact_stress(force, face_width, material: Material, r_star) -> np.ndarray:
    """Hertz stress sigma_H = sqrt(F*E/(2*pi*(1-nu^2)*b*R*)) [MPa]."""
    return np.sqrt(np.maximum(force, 0.0) / (np.pi * material.compliance * face_width * r_star))


@dataclass(frozen=True)
class LoadResult:
    """Load distribution for one sense of torque; per-pin arrays ``batch + (z_p,)``."""

    reference_force: np.ndarray
    """F_max, the force at the arm r'_c [N], shape ``batch``."""
    forces: np.ndarray
    """Pin forces F_i, zero out of contact [N]."""
    contact: np.ndarray
    """True where a pin carries load."""
    max_deformation: np.ndarray
    """delta_max = W_max(F_max) [mm], shape ``batch``."""
    stress: np.ndarray
    """Hertz stress at each pin from rho(phi_i) [MPa]."""
    residual: np.ndarray
    """sum F_i*|l_i| - T_c [N*mm], shape ``batch``."""
    iterations: np.ndarray
    """Newton iterations used, shape ``batch``."""
    converged: np.ndarray
    """Per-sample convergence flag, shape ``batch``."""

    @property
    def teeth_in_contact(self) -> np.ndarray:
        """Number of pins carrying load, shape ``batch``."""
        return np.sum(self.contact, axis=-1)

    @property
    def max_pin_force(self) -> np.ndarray:
        """Largest pin force max_i F_i [N] (slightly below F_max)."""
        return np.max(self.forces, axis=-1)

    @property
    def max_stress(self) -> np.ndarray:
        """Largest Hertz stress over the pins [MPa]."""
        return np.max(np.where(self.contact, self.stress, 0.0), axis=-1)

    def pin_range(self):
        """(first, last) pin index in contact, -1 where none; shape ``batch`` each."""
        idx = np.arange(self.contact.shape[-1])
        any_ = np.any(self.contact, axis=-1)
        first = np.where(any_, np.argmax(self.contact, axis=-1), -1)
        last = np.where(any_, idx[-1] - np.argmax(self.contact[..., ::-1], axis=-1), -1)
        return first, last


def load_distribution(gear: Gear, material: Material, lever, clearance, torque, *, rho_ref, rho_pins,
                      hertz: str = "corrected", approach: str = "puttock-thwaite",
                      tol: float = 1e-12, max_iter: int = 60) -> LoadResult:
    """Solve the load distribution of SPEC section 3 on the whole batch.

    Parameters
    ----------
    lever : array ``batch + (z_p,)``
        Force arm |l_i| of the pins of the loaded flank, 0 (or NaN) for the others [mm].
    clearance : array ``batch + (z_p,)``
        Clearance after take-up Delta_i [mm]; NaN or inf excludes a pin.
    torque : array ``()`` or ``(S,)``
        Disc torque T_c > 0 [N*mm].
    rho_ref : array ``()`` or ``(S,)``
        Curvature radius used in W_max, signed [mm] (the simple method: rho(phi0)).
    rho_pins : array ``batch + (z_p,)``
        Curvature radius at each pin for the contact stress, signed [mm].
    """
    choose(hertz, HERTZ_CONSTANTS, "hertz")
    const = choose(approach, APPROACHES, "approach")
    torque = np.asarray(torque, float)
    if np.any(~(torque > 0)):
        raise ModelInputError(f"disc torque = {describe(torque)} N*mm must be > 0")
    col = lambda x: np.asarray(x, float)[..., None] if np.ndim(x) else np.asarray(x, float)
    rc = gear.pitch_radius
    lever = np.asarray(lever, float)
    usable = np.isfinite(clearance) & np.isfinite(lever) & (lever > 0)
    lev = np.where(usable, lever, 0.0)
    clr = np.where(usable, clearance, np.inf)
    batch = np.broadcast_shapes(lev.shape[:-1], clr.shape[:-1], np.shape(torque), np.shape(rc),
                                np.shape(rho_ref), np.shape(material.compliance), np.shape(gear.face_width))
    lev = np.broadcast_to(lev, batch + lev.shape[-1:])
    clr = np.broadcast_to(clr, batch + clr.shape[-1:])
    unit = lev / col(np.broadcast_to(rc, batch))  # l_i / r'_c

    # W(F) = alpha*F*(beta - ln F)
    r_star_ref = reduced_radius(gear.pin_radius, rho_ref)
    c2f = HERTZ_CONSTANTS[hertz](material.compliance, gear.face_width, r_star_ref)
    alpha = np.broadcast_to(material.compliance / (np.pi * gear.face_width), batch)
    beta = np.broadcast_to(const + np.log(16.0 * gear.pin_radius * np.abs(rho_ref) / c2f), batch)
    torque = np.broadcast_to(torque, batch)

    def residual(x):
        """h(x) = F*G(W)/W - T_c and its derivative in x = ln F."""
        force = np.exp(x)
        w = alpha * force * (beta - x)
        dw = alpha * force * (beta - x - 1.0)  # dW/dx
        excess = unit * w[..., None] - clr
        on = excess > 0
        g = np.sum(np.where(on, excess, 0.0) * lev, axis=-1)
        dg = np.sum(np.where(on, unit * lev, 0.0), axis=-1) * dw
        ratio = force / w  # F/W
        dratio = ratio - force * dw / w**2
        return ratio * g - torque, dratio * g + ratio * dg

    total = np.sum(unit * lev, axis=-1)
    if np.any(total <= 0):
        raise ModelInputError("no pin of the loaded flank has a positive force arm")
    lo = np.log(torque / total)  # h(lo) <= 0: every pin in contact with zero clearance
    hi = lo + np.log(2.0)
    h_hi, _ = residual(hi)
    for _ in range(200):
        grow = h_hi <= 0
        if not grow.any():
            break
        hi = np.where(grow, hi + np.log(4.0), hi)
        h_hi, _ = residual(hi)
    x = hi.copy()
    done = np.zeros(batch, bool)
    iterations = np.zeros(batch, int)
    for _ in range(max_iter):
        h, dh = residual(x)
        solved = np.abs(h) <= tol * torque
        lo = np.where(h < 0, x, lo)
        hi = np.where(h > 0, x, hi)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = x - h / dh
        bad = ~np.isfinite(newton) | (newton < lo) | (newton > hi)
        new = np.where(bad, 0.5 * (lo + hi), newton)
        iterations = iterations + ~done
        keep = done | solved
        small = np.abs(new - x) < tol
        x = np.where(keep, x, new)
        done = keep | small
        if done.all():
            break
    if not done.all():
        warnings.warn(f"load distribution did not converge in {max_iter} iterations for "
                      f"{int((~done).sum())} of {done.size} samples", ConvergenceWarning, stacklevel=2)
    force_ref = np.exp(x)
    w = alpha * force_ref * (beta - x)
    excess = unit * w[..., None] - clr
    contact = excess > 0
    forces = np.where(contact, force_ref[..., None] * excess / w[..., None], 0.0)
    res = np.sum(forces * lev, axis=-1) - torque
    r_star = reduced_radius(gear.pin_radius if np.ndim(gear.pin_radius) == 0 else gear.pin_radius[..., None],
                            rho_pins)
    stress = np.sqrt(forces / (np.pi * col(material.compliance) * col(gear.face_width) * r_star))
    return LoadResult(reference_force=force_ref, forces=forces, contact=contact, max_deformation=w,
                      stress=np.where(contact, stress, 0.0), residual=res, iterations=iterations, converged=done)

