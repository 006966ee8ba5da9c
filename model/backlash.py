"""Free angle, dead band, backlash, torque-angle curve and lost motion (SPEC section 4).

One disc, one sense: the free angle theta is the smallest closing angle of the
flank's pins (a minimum, not a sum: E13).  Dead band = theta+ + theta- (mesh
only).  The crank-bearing radial clearance u lets the output turn by u/R_k per
side in series with the mesh.  Elastic wind-up at disc torque T is
beta_el(T) = delta_max(T)/r'_c.  Without friction the loading and unloading
branches coincide, so theta_mid(+B) - theta_mid(-B) is
LM = theta+ + theta- + beta_el+(B) + beta_el-(B) + 2u/R_k
(Nabtesco and GB/T 40731 definition, B the disc torque at the band).
Torsional stiffness (:func:`secant_stiffness`): the slope of the output torque against the output angle
between two torques of one sense; the wind-up is that of one disc at its share of the output torque.
"""

from __future__ import annotations

import numpy as np

from .errors import ModelInputError, describe

__all__ = ["series_play", "backlash", "torque_angle", "lost_motion", "secant_stiffness"]


def series_play(crank_bearing_clearance, crank_circle_radius) -> np.ndarray:
    """Output rotation u/R_k allowed per side by the crank-bearing radial clearance [rad]."""
    u = np.asarray(crank_bearing_clearance, float)
    if np.any(u < 0):
        raise ModelInputError(f"crank_bearing_clearance = {describe(u)} mm must be >= 0")
    if np.all(u == 0):
        return np.zeros_like(u)
    r = np.asarray(crank_circle_radius, float) if crank_circle_radius is not None else np.nan
    if not np.all(r > 0):
        raise ModelInputError(f"crank_circle_radius = {describe(crank_circle_radius)} mm must be > 0 "
                              f"when the crank-bearing clearance is non-zero")
    return u / r


def backlash(free_angle, play) -> np.ndarray:
    """Backlash = dead band theta+ + theta- plus the series play of both sides [rad]."""
    return free_angle[..., 0] + free_angle[..., 1] + 2.0 * np.asarray(play)


def torque_angle(torque, free_angle, windup_pos, windup_neg, play) -> np.ndarray:
    """theta(T) = sign(T)*(theta_sense + beta_el(|T|) + u/R_k) [rad].

    ``torque`` ``(N,)`` disc torques [N*mm]; ``windup_pos``/``windup_neg`` ``(N,)``
    the elastic wind-up of the right/left flank at |T| [rad]; ``free_angle`` ``(2,)``.  Or a batch of designs at
    one torque each: ``torque``, the wind-ups and ``play`` ``()`` or ``(S,)``, ``free_angle`` ``(S, 2)``.
    """
    torque = np.asarray(torque, float)
    free_angle = np.asarray(free_angle)
    pos = free_angle[..., 0] + windup_pos + play
    neg = free_angle[..., 1] + windup_neg + play
    return np.where(torque > 0, pos, np.where(torque < 0, -neg, 0.0))


def lost_motion(free_angle, windup_band_pos, windup_band_neg, play) -> np.ndarray:
    """Lost motion theta_mid(+B) - theta_mid(-B) without friction [rad]."""
    return (free_angle[..., 0] + free_angle[..., 1] + windup_band_pos + windup_band_neg
            + 2.0 * np.asarray(play))


def secant_stiffness(output_torque_low, output_torque_high, angle_low, angle_high) -> np.ndarray:
    """Slope (T_high - T_low)/(theta_high - theta_low) of the torque-angle curve of one sense [N*mm/rad].

    Output torques [N*mm] and the output angles at them [rad] (``()`` or ``(S,)``), both of one sense and of
    one branch (no friction: loading = unloading), so the free angle and the series play, which are the same
    at both torques, cancel.  The Nabtesco catalogue's torsional rigidity b/a is this slope between 50 % and
    100 % of the rated torque.  NaN where an angle is NaN (interference).
    """
    rise = np.asarray(angle_high, float) - np.asarray(angle_low, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (np.asarray(output_torque_high, float) - np.asarray(output_torque_low, float)) / rise
