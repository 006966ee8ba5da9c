"""Two discs, one reducer (issue 12, item 6): the torque split between the discs and the unit's figures.

An RV reducer's cycloid stage has two discs on the same pins and the same crankshafts, at crank phases psi (disc
A) and psi + pi (disc B).  Each disc has its own modification and its own errors, so each has its own clearance
(:func:`topomod.model.transmission.clearance_with_errors` at its own phase) and its own torque-angle curve: in the
sense s it turns freely up to its free angle theta_d,s and beyond it carries the torque T_d whose elastic wind-up
beta_el,d(T_d) (:func:`topomod.model.evaluate.flank_windup`, the compiled load solve) takes up the rest.  The
carrier is rigid, so both discs turn the output through one angle beta, and the output torque T splits between
them so that

    theta_A + beta_el,A(T_A) = theta_B + beta_el,B(T_B) = beta,   T_A + T_B = T,   T_d = 0 while beta <= theta_d.

:func:`split_torque` solves this per sample and sense for the share x = T_A/T of disc A: the mismatch
theta_A + beta_el,A(x T) - theta_B - beta_el,B((1 - x) T) rises with x, so x = 1 where it is <= 0 at x = 1 (disc B
stays free), x = 0 where it is >= 0 at x = 0, and otherwise the root in (0, 1) by
``scipy.optimize.elementwise.find_root`` on the whole batch.  The unit (:func:`unit_figures`):

* free angle of a sense: min(theta_A,s, theta_B,s), the first disc to close; dead band their sum over the senses,
  backlash the dead band + 2u/R_k (the crank-bearing play, taken equal for both discs, in series);
* lost motion theta_mid(+B) - theta_mid(-B) = beta_+(B) + beta_-(B) + 2u/R_k at the band torque B = band x rated
  output torque (the whole output torque: the split is computed, not a share);
* torsional stiffness (T_R - T_R/2)/(beta(T_R) - beta(T_R/2)) over STIFFNESS_RANGE of
  :mod:`topomod.model.evaluate` and band stiffness band*T_R/(beta(band*T_R) - theta_unit), per sense;
* transmission error (:func:`unit_transmission_error`): s*beta_s(psi, T) minus its mean over the period, with the
  definitions of :mod:`topomod.model.transmission`.

Assumed: a rigid carrier and crankshafts (the discs differ only in their mesh), equal pins for both discs (one pin
set, its errors seen by each disc at its own phase), the same crank-bearing play for both, no friction, no
interaction of the discs through the pins' bending.  Batches: every parameter ``()`` or ``(S,)``; results
``batch`` or ``batch + (2,)`` (senses: clockwise, counterclockwise).  A design where either disc interferes, or
where the two discs together leave a negative dead band (they jam each other: a preload this model does not
solve), gets NaN figures and ``interference`` True.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize.elementwise import find_root

from . import backlash as bl
from .batch import batch_shape, batch_size, chunked, take, take_rows
from .deviations import Deviations
from .errors import ModelInputError
from .evaluate import OUTPUTS, STIFFNESS_RANGE, flank_load, flank_windup
from .stage import APPROACH_NAMES, EXACT, HERTZ_NAMES, SENSE_SUFFIXES, SENSES
from .params import Gear, Material, Modification
from .takeup import INTERFERENCE_TOL, Clearance
from .transmission import (PHASES_PER_MESH, TransmissionError, clearance_with_errors, fundamental_order,
                           period_name, period_phases)

__all__ = ["SHARE_TOL", "Split", "disc_clearances", "split_torque", "ReducerResult", "evaluate_reducer",
           "UNIT_OUTPUTS", "unit_outputs", "unit_transmission_error"]


#: Absolute tolerance of the share x = T_A/T of the root find [-] (the wind-up itself is solved to ~1e-12).
SHARE_TOL = 1e-14


@dataclass(frozen=True)
class Split:
    """The torque split of one sense; ``(n,)`` arrays over a flat batch."""

    torque: np.ndarray
    """Torque carried by disc A and disc B, ``(n, 2)`` [N*mm]; they sum to the output torque."""
    angle: np.ndarray
    """Common disc rotation beta in the sense's closing direction, free angle included, ``(n,)`` [rad]."""
    mismatch: np.ndarray
    """theta_A + beta_el,A(T_A) - (theta_B + beta_el,B(T_B)) where both discs carry load, else 0, ``(n,)`` [rad]."""
    converged: np.ndarray
    """The root find and every wind-up solve in it converged (True where the split is at an end), ``(n,)``."""

    @property
    def share(self) -> np.ndarray:
        """T_A/T, the share of disc A (at psi), ``(n,)`` [-]."""
        return self.torque[:, 0] / np.sum(self.torque, axis=-1)


def disc_clearances(gear: Gear, mods: tuple, phase, deviations: tuple, model: str) -> tuple[Clearance, Clearance]:
    """Clearance of disc A at ``phase`` and of disc B at ``phase`` + pi, each with its own modification and errors
    (``mods``, ``deviations``: pairs; an error None is none), by the clearance model ``model``."""
    return tuple(clearance_with_errors(gear, mod, np.asarray(phase, float) + shift, dev, model)
                 for mod, dev, shift in zip(mods, deviations, (0.0, np.pi), strict=True))


def _windup(gear, material, clr, torque, rows, sense, options, solved) -> np.ndarray:
    """Wind-up of one disc at ``torque`` ``(m,)`` for the flat samples ``rows`` ``(m,)``, 0 where torque is 0 [rad];
    a load solve that does not converge clears its sample's entry of ``solved`` ``(n,)``."""
    out = np.zeros(torque.shape)
    loaded = torque > 0
    if loaded.any():
        r = rows[loaded]
        out[loaded], ok = flank_windup(take(gear, r), take(material, r), take(clr, r), torque[loaded], sense,
                                       **options, with_converged=True)
        np.logical_and.at(solved, r, np.asarray(ok, bool))
    return out


def split_torque(gear: Gear, material: Material, clearances: tuple, output_torque, sense: int, *, hertz: str,
                 approach: str) -> Split:
    """Split the output torque ``output_torque`` ``(n,)`` > 0 [N*mm] of the sense ``sense`` between the two discs
    (module docstring).  ``clearances``: the two discs' Clearance on a flat batch, per-pin fields ``(n, z_p)``;
    ``gear``, ``material`` fields ``()`` or ``(n,)``.  Samples where a disc interferes give NaN."""
    options = dict(hertz=hertz, approach=approach)
    column = 0 if sense > 0 else 1
    theta_a, theta_b = (c.free_angle[:, column] for c in clearances)
    n = theta_a.shape[0]
    torque = np.broadcast_to(np.asarray(output_torque, float), (n,))
    rows = np.arange(n)
    bad = clearances[0].interference | clearances[1].interference
    ok = rows[~bad]
    solved = np.ones(n, bool)  # every wind-up solve of the sample converged
    wind = lambda d, t, r: _windup(gear, material, clearances[d], t, r, sense, options, solved)
    share = np.full(n, np.nan)
    converged = ~bad
    full = np.zeros((2, n))
    full[:, ok] = wind(0, torque[ok], ok), wind(1, torque[ok], ok)
    with np.errstate(invalid="ignore"):  # a jammed flank's -inf free angle: an interfering sample, not used
        high = theta_a + full[0] - theta_b   # mismatch at x = 1: <= 0, disc B never closes
        low = theta_a - theta_b - full[1]    # mismatch at x = 0: >= 0, disc A never closes
    share[ok] = np.where(high[ok] <= 0, 1.0, np.where(low[ok] >= 0, 0.0, np.nan))
    inner = rows[~bad & np.isnan(share)]
    if inner.size:
        def mismatch(x, r):
            shape, r = x.shape, np.broadcast_to(r, x.shape).astype(int).ravel()
            x = x.ravel()
            value = np.where(x == 1.0, high[r], low[r])  # the bracket's ends: computed above
            mid = (x > 0.0) & (x < 1.0)
            rm, xm = r[mid], x[mid]
            value[mid] = (theta_a[rm] + wind(0, xm * torque[rm], rm) - theta_b[rm]
                          - wind(1, (1.0 - xm) * torque[rm], rm))
            return value.reshape(shape)

        found = find_root(mismatch, (np.zeros(inner.size), np.ones(inner.size)), args=(inner.astype(float),),
                          tolerances=dict(xatol=SHARE_TOL, xrtol=0.0, fatol=0.0, frtol=0.0))
        share[inner] = found.x
        converged[inner] = found.success
    parts = np.stack([share * torque, (1.0 - share) * torque], axis=-1)
    angles = np.full((2, n), np.nan)
    for d, theta in enumerate((theta_a, theta_b)):
        windup = np.where(share == (1.0, 0.0)[d], full[d], np.nan)  # the disc that carries it all: computed above
        need = ok[np.isnan(windup[ok])]
        windup[need] = wind(d, parts[need, d], need)
        angles[d, ok] = theta[ok] + windup[ok]
    carries = parts > 0
    angle = np.where(carries[:, 0], angles[0], angles[1])
    mismatch = np.where(carries.all(axis=-1), angles[0] - angles[1], np.where(bad, np.nan, 0.0))
    return Split(torque=parts, angle=angle, mismatch=mismatch, converged=converged & solved)


@dataclass(frozen=True)
class ReducerResult:
    """Figures of the two-disc unit; ``batch`` (or ``batch + (2,)`` per sense: clockwise, counterclockwise)."""

    clearance_a: Clearance
    """The Clearance of disc A (at psi), per-pin fields ``(n, z_p)`` (n = 1 for a single design)."""
    clearance_b: Clearance
    """The Clearance of disc B (at psi + pi), the same shapes."""
    free_angle: np.ndarray
    """Free angle of the unit per sense, the first disc to close, ``batch + (2,)`` [rad]."""
    dead_band: np.ndarray
    """Sum of the unit's free angles [rad]."""
    play: np.ndarray
    """Series play u/R_k per side [rad]."""
    backlash: np.ndarray
    """Dead band plus the series play of both sides [rad]."""
    lost_motion: np.ndarray
    """beta_+(B) + beta_-(B) + 2u/R_k at the band torque B = band x rated output torque [rad]."""
    stiffness: np.ndarray
    """Output-side secant slope between STIFFNESS_RANGE of the rated output torque, ``batch + (2,)`` [N*mm/rad]."""
    band_stiffness: np.ndarray
    """Output-side slope from the unit's free angle to the band torque, ``batch + (2,)`` [N*mm/rad]."""
    disc_torque: np.ndarray
    """Torque of disc A and disc B at the load case's output torque, ``batch + (2, 2)`` (sense, disc) [N*mm]."""
    load_angle: np.ndarray
    """Common disc rotation at the load case's output torque in each sense's closing direction, free angle
    included, ``batch + (2,)`` [rad]."""
    band_share: np.ndarray
    """Share of disc A at the band torque, ``batch + (2,)`` [-]."""
    rated_share: np.ndarray
    """Share of disc A at the rated output torque, ``batch + (2,)`` [-]."""
    interference: np.ndarray
    """A disc interferes, or the two together leave a negative dead band (NaN figures), ``batch``."""
    converged: np.ndarray
    """Every clearance and split solve converged, ``batch``."""

    @property
    def clearance(self) -> tuple[Clearance, Clearance]:
        """(disc A, disc B)."""
        return self.clearance_a, self.clearance_b

    @property
    def share(self) -> np.ndarray:
        """Share of disc A at the load case's output torque, ``batch + (2,)`` [-]."""
        return self.disc_torque[..., 0] / np.sum(self.disc_torque, axis=-1)


def evaluate_reducer(gear: Gear, material: Material, modification: Modification, *, output_torque,
                     rated_output_torque, band, modification_b: Modification | None = None,
                     deviations: Deviations | None = None, deviations_b: Deviations | None = None, phase=0.0,
                     crank_bearing_clearance=0.0, crank_circle_radius=None, clearance_model: str = EXACT,
                     hertz: str = HERTZ_NAMES[0], approach: str = APPROACH_NAMES[0]) -> ReducerResult:
    """The two-disc unit at crank phase ``phase`` (disc A; disc B at ``phase`` + pi).

    Parameters
    ----------
    modification, modification_b
        Modification of disc A and of disc B (None: the same as disc A).
    deviations, deviations_b : Deviations or None
        Errors seen by disc A and by disc B.  The pins are common: give the same pin and housing errors to both (each
        disc sees them at its own phase) and each disc its own profile, pitch and modification errors.
    output_torque : ``()`` or ``(S,)``
        Output torque of the load case, split between the discs (``disc_torque``) [N*mm].
    rated_output_torque : ``()`` or ``(S,)``
        Rated output torque T_R: base of the stiffness range and of the lost-motion band [N*mm].
    band : float
        Lost-motion band as a fraction of the rated output torque [-].

    Large batches are evaluated in chunks of samples (:mod:`topomod.model.batch`).
    """
    kwargs = dict(output_torque=np.asarray(output_torque, float),
                  rated_output_torque=np.asarray(rated_output_torque, float), band=float(band),
                  modification_b=modification if modification_b is None else modification_b,
                  deviations=deviations, deviations_b=deviations_b, phase=np.asarray(phase, float),
                  crank_bearing_clearance=np.asarray(crank_bearing_clearance, float),
                  crank_circle_radius=None if crank_circle_radius is None else np.asarray(crank_circle_radius, float),
                  clearance_model=clearance_model, hertz=hertz, approach=approach)
    shape = batch_shape(gear, material, modification, *kwargs.values())
    out = chunked(_evaluate, batch_size(shape), gear, material, modification, **kwargs)
    if shape:
        return out
    lead = lambda v: v.reshape(v.shape[1:]) if isinstance(v, np.ndarray) and v.ndim >= 1 else v
    return ReducerResult(**{name: value if name.startswith("clearance") else lead(value)
                            for name, value in vars(out).items()})


def _flat(obj, size: int):
    """A parameter dataclass (or array) with every batched field broadcast to a flat leading axis of ``size``."""
    return take_rows(obj, np.arange(size), size)


def _evaluate(gear, material, modification, *, output_torque, rated_output_torque, band, modification_b,
              deviations, deviations_b, phase, crank_bearing_clearance, crank_circle_radius, clearance_model, hertz,
              approach) -> ReducerResult:
    """:func:`evaluate_reducer` on one chunk, flat batch ``(n,)``."""
    n = batch_size(batch_shape(gear, material, modification, modification_b, deviations, deviations_b, output_torque,
                               rated_output_torque, phase, crank_bearing_clearance, crank_circle_radius))
    gear, material = _flat(gear, n), _flat(material, n)
    phase = np.broadcast_to(phase, (n,))
    clearances = disc_clearances(gear, (_flat(modification, n), _flat(modification_b, n)), phase,
                                 (_flat(deviations, n), _flat(deviations_b, n)), clearance_model)
    play = np.broadcast_to(bl.series_play(crank_bearing_clearance, crank_circle_radius), (n,))
    rated = np.broadcast_to(rated_output_torque, (n,))
    theta = np.minimum(clearances[0].free_angle, clearances[1].free_angle)
    dead_band = theta[:, 0] + theta[:, 1]
    bad = clearances[0].interference | clearances[1].interference | ~(dead_band >= -INTERFERENCE_TOL)
    options = dict(hertz=hertz, approach=approach)
    angle = lambda torque, sense: split_torque(gear, material, clearances, torque, sense, **options)
    low, high = (f * rated for f in STIFFNESS_RANGE)
    figures = {name: [] for name in ("rated", "band", "load", "load_angle", "band_share", "rated_share", "stiff",
                                     "band_stiff")}
    converged = clearances[0].converged & clearances[1].converged
    for column, sense in enumerate(SENSES):
        at = {name: angle(torque, sense) for name, torque in
              (("low", low), ("high", high), ("band", band * rated), ("load", np.broadcast_to(output_torque, (n,))))}
        converged = converged & np.logical_and.reduce([s.converged | bad for s in at.values()])
        figures["band"].append(at["band"].angle)
        figures["load"].append(at["load"].torque)
        figures["load_angle"].append(at["load"].angle)
        figures["band_share"].append(at["band"].share)
        figures["rated_share"].append(at["high"].share)
        figures["stiff"].append(bl.secant_stiffness(low, high, at["low"].angle, at["high"].angle))
        figures["band_stiff"].append(bl.secant_stiffness(0.0, band * rated, theta[:, column], at["band"].angle))
    nan = lambda v: np.where(bad.reshape(bad.shape + (1,) * (np.ndim(v) - 1)), np.nan, v)
    stack = lambda name: nan(np.stack(figures[name], axis=1))
    return ReducerResult(clearance_a=clearances[0], clearance_b=clearances[1], free_angle=theta, dead_band=dead_band,
                         play=play, backlash=bl.backlash(theta, play),
                         lost_motion=nan(figures["band"][0] + figures["band"][1] + 2.0 * play),
                         stiffness=stack("stiff"), band_stiffness=stack("band_stiff"), disc_torque=stack("load"),
                         load_angle=stack("load_angle"),
                         band_share=stack("band_share"), rated_share=stack("rated_share"), interference=bad,
                         converged=converged)


#: Per-sample scalars of :func:`unit_outputs`, internal units (rad, N*mm/rad, N, MPa, count, share): the keys of
#: topomod.model.evaluate.OUTPUTS (so that a Monte Carlo can read either: the clockwise sense unsuffixed, the
#: counterclockwise one with ``_counterclockwise``) and the unit's band stiffness and split.
UNIT_OUTPUTS = (*OUTPUTS, "band_stiffness", "heavier_share")


def unit_outputs(gear: Gear, material: Material, modification: Modification, **kwargs) -> dict:
    """Per-sample scalar outputs of the two-disc unit (keys :data:`UNIT_OUTPUTS`, ``batch`` arrays): the forward
    model a Monte Carlo of two discs calls per (sample, crank phase) row, with the keyword arguments of
    :func:`evaluate_reducer`.

    Free angles, dead band, backlash, lost motion: the unit's.  Per sense (clockwise unsuffixed, counterclockwise
    ``_counterclockwise``, as topomod.model.evaluate.stage_outputs): the torsional stiffness; the loaded output
    angle s*(beta_s + u/R_k) at ``output_torque``; the loads, each disc's load distribution
    (topomod.model.evaluate.flank_load) at its computed torque at ``output_torque``: max_contact_force,
    max_pin_force and max_contact_stress the larger of the two discs, teeth_in_contact the count of the heavier
    disc.  band_stiffness: the smaller sense.  heavier_share: the larger of the two discs' shares at
    ``output_torque`` over both senses.  NaN (interference True) where :func:`evaluate_reducer` flags interference.
    """
    shape = batch_shape(gear, material, modification, *kwargs.values())
    unit = evaluate_reducer(gear, material, modification, **kwargs)
    flat = lambda v: np.reshape(v, (batch_size(shape),) + np.shape(v)[len(shape):])
    n = batch_size(shape)
    gear_n, material_n = _flat(gear, n), _flat(material, n)
    torque = flat(unit.disc_torque)                                  # (n, sense, disc)
    force, pin_force, stress = (np.zeros((n, 2, 2)) for _ in range(3))
    teeth = np.zeros((n, 2, 2))
    options = dict(hertz=kwargs.get("hertz", HERTZ_NAMES[0]), approach=kwargs.get("approach", APPROACH_NAMES[0]))
    rows = np.arange(n)
    for d, clr in enumerate(unit.clearance):
        for column, sense in enumerate(SENSES):
            loaded = rows[torque[:, column, d] > 0]
            if loaded.size:
                result = flank_load(take(gear_n, loaded), take(material_n, loaded), take(clr, loaded),
                                    torque[loaded, column, d], sense, **options)
                force[loaded, column, d] = result.reference_force
                pin_force[loaded, column, d] = result.max_pin_force
                stress[loaded, column, d] = result.max_stress
                teeth[loaded, column, d] = result.teeth_in_contact
    bad = flat(unit.interference)
    heavier = np.argmax(torque, axis=-1)                              # (n, sense): the disc carrying more
    heavier_teeth = np.take_along_axis(teeth, heavier[..., None], axis=-1)[..., 0]
    share = flat(unit.share)
    nan = lambda v: np.where(bad, np.nan, v)
    free = flat(unit.free_angle)
    out = {"free_angle_right": free[:, 0], "free_angle_left": free[:, 1], "dead_band": flat(unit.dead_band),
           "backlash": flat(unit.backlash), "lost_motion": flat(unit.lost_motion), "interference": bad,
           "converged": flat(unit.converged), "band_stiffness": np.min(flat(unit.band_stiffness), axis=-1),
           "heavier_share": nan(np.max(np.maximum(share, 1.0 - share), axis=-1))}
    stiffness, angle, play = flat(unit.stiffness), flat(unit.load_angle), np.broadcast_to(flat(unit.play), (n,))
    for column, (sense, suffix) in enumerate(zip(SENSES, SENSE_SUFFIXES)):
        out |= {"teeth_in_contact" + suffix: nan(heavier_teeth[:, column]),
                "max_contact_force" + suffix: nan(np.max(force[:, column], axis=-1)),
                "max_pin_force" + suffix: nan(np.max(pin_force[:, column], axis=-1)),
                "max_contact_stress" + suffix: nan(np.max(stress[:, column], axis=-1)),
                "torsional_stiffness" + suffix: stiffness[:, column],
                "output_angle" + suffix: nan(sense * (angle[:, column] + play))}
    return {k: v.reshape(shape) for k, v in out.items()}


def unit_transmission_error(gear: Gear, material: Material, modification: Modification, *, torques,
                            modification_b: Modification | None = None, deviations: Deviations | None = None,
                            deviations_b: Deviations | None = None, per_mesh: int = PHASES_PER_MESH,
                            clearance_model: str = EXACT, hertz: str = HERTZ_NAMES[0],
                            approach: str = APPROACH_NAMES[0]) -> TransmissionError:
    """Transmission error of the two-disc unit at each output torque of ``torques`` (``(T,)``, > 0) [N*mm]: at each
    crank phase psi the common angle beta_s(psi, T) of :func:`split_torque` (disc A at psi, disc B at psi + pi),
    s*beta_s minus its mean over the period both discs' errors need (:mod:`topomod.model.transmission`).

    The record's ``takeup`` is the unit's free angle per sense and phase, ``windup`` the angle beyond it
    (beta - min(theta_A, theta_B)).  Every parameter ``()`` or ``(S,)``.
    """
    torque = np.atleast_1d(np.asarray(torques, float))
    if torque.ndim != 1 or not np.all(np.isfinite(torque) & (torque > 0)):
        raise ModelInputError(f"torques = {torques!r} is out of range; allowed: finite output torques > 0 [N*mm]")
    modification_b = modification if modification_b is None else modification_b
    order = math.gcd(fundamental_order(gear, deviations), fundamental_order(gear, deviations_b))  # both discs repeat
    psi = period_phases(gear, order, per_mesh)
    k = psi.size
    batch = batch_shape(gear, material, modification, modification_b, deviations, deviations_b)
    samples = batch_size(batch)
    rows = np.repeat(np.arange(samples), k)
    flat = [take_rows(x, rows, samples) for x in (gear, material, modification, modification_b, deviations,
                                                 deviations_b)]
    out = chunked(_unit_series, samples * k, *flat,
                  phase=np.tile(psi, samples), torque=tuple(torque), clearance_model=clearance_model, hertz=hertz,
                  approach=approach)
    lead = batch + (k,)
    takeup = np.moveaxis(out["takeup"].reshape(lead + (2,)), -2, -1)                # batch + (2, K)
    angle = np.moveaxis(out["angle"].reshape(lead + (torque.size, 2)), -3, -1)     # batch + (T, 2, K)
    interference = out["interference"].reshape(lead).any(axis=-1)
    converged = out["converged"].reshape(lead).all(axis=-1)
    sense = np.array(SENSES, float)[:, None]
    with np.errstate(invalid="ignore"):
        signed = sense * angle
        error = signed - np.mean(signed, axis=-1, keepdims=True)
    error = np.where(np.asarray(interference)[..., None, None, None], np.nan, error)
    return TransmissionError(phase=psi, order=order, period=period_name(gear, order), teeth=gear.teeth,
                             torque=torque, takeup=takeup, windup=angle - takeup[..., None, :, :], error=error,
                             interference=interference, converged=converged)


def _unit_series(gear, material, mod_a, mod_b, dev_a, dev_b, *, phase, torque, clearance_model, hertz,
                 approach) -> dict:
    """Unit free angles and common angles of one chunk of (sample, phase) rows."""
    n = np.shape(phase)[0]
    gear, material = _flat(gear, n), _flat(material, n)
    mods = (_flat(mod_a, n), _flat(mod_b, n))
    deviations = (_flat(dev_a, n), _flat(dev_b, n))
    clearances = disc_clearances(gear, mods, phase, deviations, clearance_model)
    theta = np.minimum(clearances[0].free_angle, clearances[1].free_angle)
    bad = (clearances[0].interference | clearances[1].interference
           | ~(theta[:, 0] + theta[:, 1] >= -INTERFERENCE_TOL))
    splits = [[split_torque(gear, material, clearances, np.full(n, t), s, hertz=hertz, approach=approach)
               for s in SENSES] for t in torque]
    angle = np.stack([np.stack([sp.angle for sp in row], axis=-1) for row in splits], axis=-2)
    converged = clearances[0].converged & clearances[1].converged
    for sp in (sp for row in splits for sp in row):  # every split solve too (NaN-masked where the unit interferes)
        converged = converged & (sp.converged | bad)
    return {"takeup": theta, "angle": np.where(bad[:, None, None], np.nan, angle), "interference": bad,
            "converged": converged}
