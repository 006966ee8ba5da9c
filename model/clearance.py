"""Initial meshing clearance per pin: closed forms `paper` and `consistent` (SPEC section 2).

The exact geometric path (the oracle of both) lives in :mod:`topomod.model.exact`, the
:class:`Clearance` result all three return in :mod:`topomod.model.takeup`; all
three are reached through :func:`clearance` with ``model=`` one of
``CLEARANCE_MODELS``.  Every model returns a :class:`Clearance` whose per-pin
fields have shape ``batch + (z_p,)``, ``batch`` being ``()`` or ``(S,)``.

Signs: gaps and clearances are normal distances [mm], positive = free.  A pin
of the right flank (0 < phi < pi) is closed by a clockwise (positive) disc
rotation, a pin of the left flank by a counter-clockwise one; each pin's gap,
closing angle and clearance refer to its own flank's closing sense.
"""

from __future__ import annotations

import numpy as np

from . import mesh
from .batch import column
from .exact import exact_clearance
from .exact_kernel import exact_clearance as compiled_exact_clearance
from .params import Gear, Modification, choose
from .relief import fit_relief, relief_offset
from .stage import CLEARANCE_MODEL_NAMES
from .takeup import INTERFERENCE_TOL, Clearance, flank_minimum  # noqa: F401 (INTERFERENCE_TOL re-exported)

__all__ = ["Clearance", "CLEARANCE_MODELS", "ENGINES", "clearance", "closed_form_gap", "side_clearance", "radial_clearance"]


def mirrored_phi(phi, flank):
    """Right-flank-equivalent mesh angle: phi for the right flank, 2*pi - phi for the left [rad]."""
    m = np.mod(phi, 2.0 * np.pi)
    return np.where(flank < 0, 2.0 * np.pi - m, m)


def _relief_at(mod: Modification, phi_right):
    return 0.0 if mod.relief is None else relief_offset(phi_right, fit_relief(mod.relief))


def closed_form_gap(gear: Gear, mod: Modification, phi, flank, *, root_s=None, lever=None) -> np.ndarray:
    """`consistent` gap before take-up, g0_i = sum of the SPEC section 2 g0 column [mm].

    Parameters
    ----------
    phi, flank : array ``batch + (z_p,)`` or ``(z_p,)``
        Mesh angles [rad] and flank numbers of the pins.
    root_s, lever : arrays like ``phi``, optional
        sqrt(S(phi)) and |l(phi)| when the caller has them already.
    """
    k1 = column(gear.k1)
    if root_s is None:
        root_s = np.sqrt(mesh.shape_factor(gear.k1, phi))
    if lever is None:
        lever = np.abs(mesh.force_arm(gear, phi, root_s=root_s))
    g0 = column(mod.equidistant) + column(mod.rotation) * lever
    if np.any(mod.shift != 0):
        g0 = g0 - column(mod.shift) * (1.0 - k1 * np.cos(phi)) / root_s
    if mod.relief is not None:
        g0 = g0 + _relief_at(mod, mirrored_phi(phi, flank))
    return g0


def side_clearance(gear: Gear, mod: Modification) -> np.ndarray:
    """Normal side clearance at phi0: Delta-c = Dr_rp - Dr_p*sqrt(1 - K1^2) + Dd*r'_c [mm] (SPEC section 2)."""
    return mod.equidistant - mod.shift * np.sqrt(1.0 - gear.k1**2) + mod.rotation * gear.pitch_radius


def radial_clearance(mod: Modification) -> np.ndarray:
    """Radial clearance at tip and root Delta-j = Dr_rp - Dr_p [mm]; a rotation adds none."""
    return np.asarray(mod.equidistant - mod.shift)


def _take_up(gap, lever, flank):
    """theta per sense = min over the flank's pins of g0/l; closing angle of each pin."""
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(flank != 0, gap / lever, np.nan)
    return beta, flank_minimum(beta, flank)


def _per_pin_theta(theta, flank):
    return np.where(flank > 0, theta[..., :1], theta[..., 1:])


def _consistent(gear: Gear, mod: Modification, phase=0.0, extra_gap=None) -> Clearance:
    phi = mesh.mesh_angles(gear.pins, phase)
    flank = mesh.flank_of(phi)
    root_s = np.sqrt(mesh.shape_factor(gear.k1, phi))
    arm = mesh.force_arm(gear, phi, root_s=root_s)  # l_i, SPEC section 2
    lever = np.abs(arm)
    gap = closed_form_gap(gear, mod, phi, flank, root_s=root_s, lever=lever)
    if extra_gap is not None:
        gap = gap + extra_gap
    shape = np.broadcast_shapes(gap.shape, arm.shape)
    gap, arm, lever, phi, flank = (np.broadcast_to(x, shape) for x in (gap, arm, lever, phi, flank))
    gap = np.where(flank != 0, gap, np.nan)
    beta, theta = _take_up(gap, lever, flank)
    clear = gap - _per_pin_theta(theta, flank) * lever
    return Clearance(phi=phi, arm=arm, flank=flank, gap=gap, closing_angle=beta, free_angle=theta,
                     clearance=clear, converged=np.ones(shape[:-1], bool), model="consistent")


def _paper(gear: Gear, mod: Modification, phase=0.0, extra_gap=None) -> Clearance:
    """The textbook forms as printed: take-up at phi0, theta = Delta-c/r'_c; relief times (1 - sin/sqrt S)."""
    if extra_gap is not None:
        raise NotImplementedError("the `paper` clearance model has no manufacturing-error terms; use `consistent`")
    k1 = column(gear.k1)
    phi = mesh.mesh_angles(gear.pins, phase)
    flank = mesh.flank_of(phi)
    arm = mesh.force_arm(gear, phi)
    s = mesh.shape_factor(gear.k1, phi)
    lever = np.abs(arm)
    unit = lever / column(gear.pitch_radius)  # |sin phi|/sqrt(S)
    factor = 1.0 - unit
    clear = (column(mod.equidistant) * factor
             - column(mod.shift) * (1.0 - k1 * np.cos(phi) - np.sqrt(1.0 - k1**2) * unit * np.sqrt(s)) / np.sqrt(s)
             + _relief_at(mod, mirrored_phi(phi, flank)) * factor)
    theta_one = side_clearance(gear, mod) / gear.pitch_radius
    shape = np.broadcast_shapes(clear.shape, arm.shape)
    clear, arm, lever, phi, flank = (np.broadcast_to(x, shape) for x in (clear, arm, lever, phi, flank))
    clear = np.where(flank != 0, clear, np.nan)
    theta = np.stack(np.broadcast_arrays(theta_one, theta_one), axis=-1)
    theta = np.broadcast_to(theta, shape[:-1] + (2,))
    gap = clear + _per_pin_theta(theta, flank) * lever
    with np.errstate(divide="ignore", invalid="ignore"):
        beta = np.where(flank != 0, gap / lever, np.nan)
    return Clearance(phi=phi, arm=arm, flank=flank, gap=gap, closing_angle=beta, free_angle=theta,
                     clearance=clear, converged=np.ones(shape[:-1], bool), model="paper")


def _exact(gear: Gear, mod: Modification, phase=0.0, extra_gap=None, *, engine: str = "compiled",
           **kwargs) -> Clearance:
    if extra_gap is not None:
        raise NotImplementedError("the exact path takes errors as geometry, not as extra gaps")
    if engine == "numpy":
        return exact_clearance(gear, mod, phase, **kwargs)
    return compiled_exact_clearance(gear, mod, phase, **kwargs)


#: Clearance models by name (SPEC section 2, names and order from :data:`topomod.model.stage.CLEARANCE_MODEL_NAMES`);
#: `exact` is the default and the oracle of the others.
CLEARANCE_MODELS = dict(zip(CLEARANCE_MODEL_NAMES, (_exact, _consistent, _paper), strict=True))


#: Implementations of the exact path: the compiled kernel of :mod:`topomod.model.exact_kernel` (the default) and
#: the numpy code of :mod:`topomod.model.exact`, the reference it is tested against.  The closed forms are numpy.
ENGINES = ("compiled", "numpy")


def clearance(gear: Gear, mod: Modification, phase=0.0, *, model: str = "exact", engine: str = "compiled",
              **kwargs) -> Clearance:
    """Clearance of every pin at crank phase ``phase`` (``()`` or ``(S,)``) [rad] by the named model.

    ``engine`` (a name in ENGINES) chooses the implementation of the exact path; the closed forms ignore it.
    """
    choose(engine, dict.fromkeys(ENGINES), "engine")
    fn = choose(model, CLEARANCE_MODELS, "clearance_model")
    return fn(gear, mod, phase, engine=engine, **kwargs) if fn is _exact else fn(gear, mod, phase, **kwargs)
