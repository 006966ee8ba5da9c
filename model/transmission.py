"""Angular transmission error of the stage over the period its errors need (issue 12, item 1).

At crank phase psi and disc torque s*T (s = +1 clockwise, closing the right flank; -1 counterclockwise), with the
input locked and no friction, the output stands at the torque-angle curve of SPEC section 4,
s*(theta_s(psi) + beta_el,s(psi, T)) (+ the series play, a constant): the free angle of that sense at that phase
(the take-up of the loaded flank, from the clearance model, with the manufacturing errors when given) plus the
elastic wind-up of that flank at the torque (:func:`topomod.model.evaluate.flank_windup`).  The transmission error
is that output angle minus its mean over the phases, positive clockwise (SPEC section 0) [rad]:

    TE_s(psi) = s*(theta_s(psi) + beta_el,s(psi, T)) - mean over psi.

Period (in crank phase psi, the eccentric's angle relative to the housing; one output turn is psi in
[0, 2*pi*z_c)): the stage repeats every 2*pi*z_c/D with D cycles per output turn, the greatest common divisor of
z_p*z_c (the mesh: every 2*pi/z_p), z_c when an error fixed to the housing breaks the symmetry of the pins (per-pin
errors that differ from pin to pin, a housing offset: every crank turn) and z_p when tooth pitch errors differ from
tooth to tooth (the disc is back at the same place relative to the eccentric every 2*pi*z_c/z_p).  Pin and tooth
errors together: D = 1, one output turn.

Orders are counted per output turn: a component with m cycles per output turn is order m.  The FFT over the
N phases of one period gives bin k = order k*D; the amplitude of order m is 2|X_k|/N (k = m/D, 0 < k < N/2), the
amplitude A of A*cos(2*pi*m*psi/(2*pi*z_c) + c); an order that is not a multiple of D is 0 (the series repeats with
the period, so it has no such component); one at or above the Nyquist bin N/2 is NaN (not resolved).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .batch import batch_shape, chunked, take_rows
from .deviations import Deviations
from .errors import ModelInputError
from .evaluate import clearance_with_errors, flank_windup
from .params import Gear, Material, Modification
from .stage import SENSES

__all__ = ["PHASES_PER_MESH", "PERIOD_NAMES", "fundamental_order", "period_phases", "TransmissionError",
           "transmission_error", "order_amplitudes", "main_orders", "clearance_with_errors"]

#: Crank phases per mesh period 2*pi/z_p of the default sampling [-].
PHASES_PER_MESH = 16

#: Names of the periods, D = z_p*z_c, z_c, z_p, 1 cycles per output turn (:func:`period_name`).
PERIOD_NAMES = ("mesh period", "crank turn", "disc pass", "output turn")

_PIN_FIELDS = ("pin_radius", "pin_radial", "pin_angular")
_TOOTH_FIELDS = ("tooth_pitch", "profile_size")


def _varies(value, count: int) -> bool:
    """True when a per-pin (per-tooth) field differs from one pin (tooth) to another in some sample."""
    value = np.asarray(value, float)
    return value.ndim == 2 and value.shape[-1] == count and bool(np.any(np.ptp(value, axis=-1) != 0))


def fundamental_order(gear: Gear, deviations: Deviations | None = None) -> int:
    """Cycles per output turn D of the period the errors need: z_p*z_c (mesh), z_c (pins), z_p (teeth) or 1."""
    d = gear.pins * gear.teeth
    if deviations is not None:
        if (any(_varies(getattr(deviations, f), gear.pins) for f in _PIN_FIELDS)
                or np.any(deviations.housing_offset_x != 0) or np.any(deviations.housing_offset_y != 0)):
            d = math.gcd(d, gear.teeth)
        if any(_varies(getattr(deviations, f), gear.teeth) for f in _TOOTH_FIELDS):
            d = math.gcd(d, gear.pins)
    return d


def period_name(gear: Gear, order: int) -> str:
    """'mesh period', 'crank turn', 'disc pass' (tooth errors alone: 1/z_p of an output turn) or 'output turn'."""
    names = {gear.pins * gear.teeth: PERIOD_NAMES[0], gear.teeth: PERIOD_NAMES[1], gear.pins: PERIOD_NAMES[2],
             1: PERIOD_NAMES[3]}
    return names[order]


def period_phases(gear: Gear, order: int, per_mesh: int = PHASES_PER_MESH) -> np.ndarray:
    """The N = per_mesh*z_p*z_c/D crank phases psi_n = P*n/N over one period P = 2*pi*z_c/D [rad], ``(N,)``."""
    if not (isinstance(per_mesh, (int, np.integer)) and per_mesh >= 2):
        raise ModelInputError(f"per_mesh = {per_mesh!r} is out of range; allowed: an integer >= 2")
    count = per_mesh * gear.pins * gear.teeth // order
    return 2.0 * np.pi * gear.teeth / order * np.arange(count) / count


@dataclass(frozen=True)
class TransmissionError:
    """Transmission error of a batch over one period; ``batch`` is ``()`` or ``(S,)``, K phases, T torques."""

    phase: np.ndarray
    """Crank phases psi_n of one period, ``(K,)`` [rad]."""
    order: int
    """Fundamental order D of the period, cycles per output turn [-]; the period is 2*pi*z_c/D of crank phase."""
    period: str
    """Name of the period ('mesh period', 'crank turn', 'disc pass', 'output turn')."""
    teeth: int
    """z_c: crank phase of one output turn 2*pi*z_c [-]."""
    torque: np.ndarray
    """Disc torques T of the series, ``(T,)`` [N*mm]."""
    takeup: np.ndarray
    """Free angle of each sense at each phase, ``batch + (2, K)``: [theta+, theta-] [rad]."""
    windup: np.ndarray
    """Elastic wind-up of the loaded flank, ``batch + (T, 2, K)`` [rad]."""
    error: np.ndarray
    """TE_s(psi) = s*(theta_s + beta_el,s) minus its mean, ``batch + (T, 2, K)``, senses (+1, -1) [rad]; NaN for
    a design that interferes at some phase."""
    interference: np.ndarray
    """The disc interferes at some phase, ``batch``."""
    converged: np.ndarray
    """Every clearance and wind-up solve converged, ``batch``."""

    @property
    def period_angle(self) -> float:
        """The period 2*pi*z_c/D in crank phase [rad]."""
        return 2.0 * np.pi * self.teeth / self.order

    @property
    def peak_to_peak(self) -> np.ndarray:
        """max - min of each series, ``batch + (T, 2)`` [rad]."""
        return np.max(self.error, axis=-1) - np.min(self.error, axis=-1)

    def amplitudes(self, orders) -> np.ndarray:
        """Amplitudes of the given orders per output turn, ``batch + (T, 2, len(orders))`` [rad]."""
        return order_amplitudes(self.error, self.order, orders)


def order_amplitudes(series, order: int, orders) -> np.ndarray:
    """Single-sided amplitudes of ``orders`` (cycles per output turn) of series sampled at N equal steps over one
    period of D = ``order`` cycles per output turn, ``series.shape[:-1] + (len(orders),)``.

    Bin k of the FFT is order k*D; amplitude 2|X_k|/N.  Orders not a multiple of D are 0, orders at or beyond the
    Nyquist bin N/2 NaN (module docstring).
    """
    series = np.asarray(series, float)
    count = series.shape[-1]
    spectrum = 2.0 * np.abs(np.fft.rfft(series, axis=-1)) / count
    out = []
    for m in orders:
        m = int(m)
        if m <= 0:
            raise ModelInputError(f"order {m} is out of range; allowed: an integer >= 1 (cycles per output turn)")
        k, rest = divmod(m, order)
        if rest:
            out.append(np.zeros(series.shape[:-1]))
        elif 2 * k >= count:
            out.append(np.full(series.shape[:-1], np.nan))
        else:
            out.append(spectrum[..., k])
    return np.stack(out, axis=-1)


def main_orders(gear: Gear) -> tuple[int, int, int, int]:
    """The orders per output turn reported: 1 (pin x tooth errors, z_p - z_c), z_c (pins: once per crank turn),
    z_p (teeth: once per turn of the eccentric relative to the disc) and z_p*z_c (the mesh)."""
    return (1, gear.teeth, gear.pins, gear.pins * gear.teeth)


def _series(gear, material, mod, *, phase, deviations, torque, clearance_model, hertz, approach) -> dict:
    """Free angles and wind-ups of one chunk of (sample, phase) rows."""
    clr = clearance_with_errors(gear, mod, phase, deviations, clearance_model)
    solves = [[flank_windup(gear, material, clr, t, s, hertz=hertz, approach=approach, with_converged=True)
               for s in SENSES] for t in torque]
    windup = np.stack([np.stack([w for w, _ in row], axis=-1) for row in solves], axis=-2)
    # every wind-up solve too (an interfering row's wind-up is not used: its flag is not read)
    converged = clr.converged & np.logical_and.reduce([ok | clr.interference for row in solves for _, ok in row])
    return {"takeup": clr.free_angle, "windup": windup, "interference": clr.interference, "converged": converged}


def transmission_error(gear: Gear, material: Material, mod: Modification, *, torques, deviations=None,
                       per_mesh: int = PHASES_PER_MESH, clearance_model: str = "exact", hertz: str = "corrected",
                       approach: str = "puttock-thwaite") -> TransmissionError:
    """Transmission error at each disc torque of ``torques`` (``(T,)``, > 0) [N*mm] over the period the errors
    need (module docstring), sampled at ``per_mesh`` phases per mesh period 2*pi/z_p.

    Every parameter may be ``()`` or ``(S,)`` (deviations ``(S, z_p)``, ``(S, z_c)``); the batch is evaluated
    at all phases at once, in chunks of samples x phases.
    """
    torque = np.atleast_1d(np.asarray(torques, float))
    if torque.ndim != 1 or not np.all(np.isfinite(torque) & (torque > 0)):
        raise ModelInputError(f"torques = {torques!r} is out of range; allowed: finite disc torques > 0 [N*mm]")
    order = fundamental_order(gear, deviations)
    psi = period_phases(gear, order, per_mesh)
    k = psi.size
    batch = batch_shape(gear, material, mod, deviations)
    samples = batch[0] if batch else 1
    rows = np.repeat(np.arange(samples), k)
    flat = [take_rows(x, rows, samples) if batch else x for x in (gear, material, mod, deviations)]
    out = chunked(_series, samples * k, *flat[:3], phase=np.tile(psi, samples), deviations=flat[3],
                  torque=tuple(torque), clearance_model=clearance_model, hertz=hertz, approach=approach)
    lead = batch + (k,)
    takeup = np.moveaxis(out["takeup"].reshape(lead + (2,)), -2, -1)                    # batch + (2, K)
    windup = np.moveaxis(out["windup"].reshape(lead + (torque.size, 2)), -3, -1)         # batch + (T, 2, K)
    interference = out["interference"].reshape(lead).any(axis=-1)
    converged = out["converged"].reshape(lead).all(axis=-1)
    sense = np.array([1.0, -1.0])[:, None]
    with np.errstate(invalid="ignore"):
        angle = sense * (takeup[..., None, :, :] + windup)
        error = angle - np.mean(angle, axis=-1, keepdims=True)
    error = np.where(np.asarray(interference)[..., None, None, None], np.nan, error)
    return TransmissionError(phase=psi, order=order, period=period_name(gear, order), teeth=gear.teeth,
                             torque=torque, takeup=takeup, windup=windup, error=error, interference=interference,
                             converged=converged)
