"""Observation model of a lost-motion (torque-angle hysteresis) test of the assembled stage, input locked.

The output angle at output torque T (both clockwise +, SPEC section 0) is

    theta(T) = theta_0 + sign(T_e) (theta_side + u/R_k + b_o/2 + beta_el(s |T_e|)) + c_o T_e,
    T_e = T - b T_f,

with theta_side the free angle of the loaded flank (closed form of SPEC section 2
at the sample's rotation Delta-delta), u/R_k the crank play per side, b_o the
backlash of the other (involute) stage referred to the output, beta_el the elastic
wind-up of the mesh at the disc torque s|T_e| (s the disc share), c_o the
compliance of the other stage and the bearings referred to the output, T_f a
Coulomb friction torque that shifts the loading branch (b = +1, torque rising)
and the unloading branch (b = -1) apart, and theta_0 the zero offset of the angle
sensor.

The dead band theta+ + theta- + 2u/R_k + b_o is one number to this test: Delta-delta,
the crank play and the other stage's backlash cannot be told apart by lost motion
alone; only their priors separate them (the report says so).  The wind-up curve
beta_el is computed once, at the nominal relief, and interpolated: for the
topological modification the working pins are conjugate, so their clearances and
the wind-up do not depend on Delta-delta, and the relief parameters, which change
the wind-up only through pins that carry load near the rated torque, are not
informed by this test.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from topomod.model.clearance import clearance
from topomod.model.evaluate import flank_windup

__all__ = ["WindupTable", "windup_table", "lost_motion_angle", "branches_from_sequence"]


@dataclasses.dataclass(frozen=True)
class WindupTable:
    """beta_el(|T_disc|) of both senses on a grid of disc torques, linear interpolation."""

    torque: np.ndarray
    """Disc torques, increasing, from 0 [N*mm]."""
    right: np.ndarray
    """Wind-up of the right flank (positive torque) [rad]."""
    left: np.ndarray
    """Wind-up of the left flank (negative torque) [rad]."""

    def __call__(self, disc_torque, sense):
        """beta_el at |disc torque| for the flank of ``sense`` (+1/-1), any shape [rad]."""
        t = np.abs(disc_torque)
        return np.where(sense > 0, np.interp(t, self.torque, self.right), np.interp(t, self.torque, self.left))


def windup_table(design, max_disc_torque: float, points: int = 96) -> WindupTable:
    """Wind-up of the nominal design (a :class:`topomod.inference.options.Design`) up to ``max_disc_torque``
    [N*mm], under the design's clearance model, Hertz constant and approach."""
    top = max(float(max_disc_torque), 1.0)
    grid = top * (np.linspace(0.0, 1.0, points) ** 2)  # dense near zero, where the curve bends
    grid[0] = 1e-9 * top
    clr = clearance(design.gear, design.modification, 0.0, model=design.stage.clearance_model)
    kw = dict(hertz=design.stage.hertz, approach=design.stage.approach)
    right = flank_windup(design.gear, design.material, clr, grid, 1, **kw)
    left = flank_windup(design.gear, design.material, clr, grid, -1, **kw)
    grid[0], right[0], left[0] = 0.0, 0.0, 0.0
    return WindupTable(grid, np.asarray(right, float), np.asarray(left, float))


def branches_from_sequence(torque) -> np.ndarray:
    """Branch of each row of a test in order: +1 while the torque rises, -1 while it falls."""
    torque = np.asarray(torque, float)
    step = np.diff(torque, prepend=torque[0])
    sign = np.sign(step)
    for i in range(1, sign.size):  # a flat step keeps the previous direction
        if sign[i] == 0:
            sign[i] = sign[i - 1]
    if sign.size and sign[0] == 0:
        sign[0] = sign[1] if sign.size > 1 else 1
    return sign.astype(np.int8)


def lost_motion_angle(design, table: WindupTable, torque, branch, *, rotation, crank_play, other_backlash,
                      other_compliance, friction, offset) -> np.ndarray:
    """Output angle [rad] at output torques ``torque`` ``(n,)`` [N*mm] for parameters ``()`` or ``(S,)``.

    ``design`` a :class:`topomod.inference.options.Design` (its gear, nominal modification and disc share);
    ``crank_play`` u/R_k per side [rad], ``other_backlash`` b_o total [rad], ``other_compliance``
    [rad per N*mm], ``friction`` T_f [N*mm], ``offset`` theta_0 [rad].  Returns ``(n,)`` or ``(S, n)``.
    """
    c = lambda v: np.asarray(v, float)[..., None] if np.ndim(v) else np.asarray(v, float)
    mod = dataclasses.replace(design.modification, rotation=rotation)
    free = clearance(design.gear, mod, 0.0, model="consistent").free_angle  # (..., 2)
    t_eff = np.asarray(torque, float) - np.asarray(branch, float) * c(friction)
    sense = np.where(t_eff >= 0, 1, -1)
    side = np.where(sense > 0, free[..., 0:1] if free.ndim > 1 else free[0], free[..., 1:2] if free.ndim > 1
                    else free[1])
    windup = table(design.load.disc_share * t_eff, sense)
    return (c(offset) + sense * (side + c(crank_play) + 0.5 * c(other_backlash) + windup)
            + c(other_compliance) * t_eff)
