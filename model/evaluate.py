"""One call from design to results: clearance, load for both senses, backlash and lost motion.

One forward pipeline (:func:`_stage`) over the steps of the stage at one crank phase: the clearance (with the
manufacturing errors as each clearance model takes them, :func:`clearance_with_errors`), the load of each sense
at +-T_c, the elastic wind-up at +-B, backlash and lost motion.  Two entries call it, vectorized over a leading
sample axis (every parameter ``()`` or ``(S,)``): :func:`evaluate_stage` keeps the per-pin arrays
(:class:`StageResult`, fields ``batch`` or ``batch + (z_p,)``), :func:`stage_outputs` reduces them to per-sample
scalars (the Monte Carlo forward model).  A design whose dead band is negative (interference) gets NaN load
results and ``interference = True``; it is never clipped.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from . import backlash as bl
from .clearance import Clearance, clearance
from .deviations import exact_arguments, first_order_gap
from .errors import ModelInputError
from .load import LoadResult, elastic_approach, load_and_approaches, load_distribution, pin_curvature
from .batch import batch_shape, chunked
from .params import Gear, Material, Modification
from .stage import CLEARANCE_MODEL_NAMES, CONSISTENT, EXACT, SENSE_SUFFIXES, SENSES

__all__ = ["StageResult", "evaluate_stage", "stage_outputs", "OUTPUTS", "SENSES", "SENSE_SUFFIXES", "ERROR_PATHS",
           "clearance_with_errors", "flank_load", "flank_windup", "STIFFNESS_RANGE", "flank_stiffness", "flank_solves",
           "torsional_stiffness"]

@dataclass(frozen=True)
class StageResult:
    """Forward-model results of one batch at one crank phase."""

    clearance: Clearance
    """Per-pin gaps, clearances and free angles."""
    load: LoadResult
    """Load distribution at +T_c (right flank)."""
    load_negative: LoadResult
    """Load distribution at -T_c (left flank)."""
    windup_band: np.ndarray
    """Elastic wind-up at +B and -B, ``batch + (2,)`` [rad]."""
    play: np.ndarray
    """Series play u/R_k per side [rad]."""
    backlash: np.ndarray
    """Dead band plus series play [rad]."""
    lost_motion: np.ndarray
    """Lost motion at +-band of rated torque [rad]."""
    windup_converged: np.ndarray
    """Both band wind-up solves (+B, -B) converged."""

    @property
    def interference(self) -> np.ndarray:
        return self.clearance.interference

    @property
    def dead_band(self) -> np.ndarray:
        return self.clearance.dead_band

    @property
    def converged(self) -> np.ndarray:
        return (self.clearance.converged & self.load.converged & self.load_negative.converged
                & self.windup_converged)


def _flank(clr: Clearance, sense: int):
    """The arms |l_i| [mm] (0 off the flank) and clearances Delta_i [mm] (NaN off the flank) of the flank loaded by
    the sense ``sense``, ``batch + (z_p,)`` each: the pins of the load solves."""
    on = clr.flank == sense
    return np.where(on, np.abs(clr.arm), 0.0), np.where(on, clr.clearance, np.nan)


def flank_load(gear: Gear, material: Material, clr: Clearance, torque, sense: int, *, hertz, approach,
               engine: str = "compiled") -> LoadResult:
    """Load distribution of one sense (+1: clockwise torque, right flank) for disc torque ``torque`` > 0.

    ``engine``: the load solve's implementation, a name in topomod.model.load.ENGINES.
    """
    lever, clearance = _flank(clr, sense)
    return load_distribution(gear, material, lever, clearance, torque, phi=clr.phi, hertz=hertz, approach=approach,
                             engine=engine)


def _windup(gear: Gear, delta):
    """Elastic wind-up beta_el = delta_max/r'_c [rad] of the approach delta_max [mm]."""
    return delta / np.asarray(gear.pitch_radius)


def flank_windup(gear: Gear, material: Material, clr: Clearance, torque, sense: int, *, hertz, approach,
                 engine: str = "compiled", with_converged: bool = False):
    """Elastic wind-up beta_el = delta_max/r'_c of one sense at disc torque ``torque`` > 0 [rad]; with
    ``with_converged`` also the load solve's per-sample convergence flag, ``(beta_el, converged)``."""
    lever, clearance = _flank(clr, sense)
    delta, converged = elastic_approach(gear, material, lever, clearance, torque, phi=clr.phi, hertz=hertz,
                                        approach=approach, engine=engine)
    windup = _windup(gear, delta)
    return (windup, converged) if with_converged else windup


def _errors_as_geometry(gear: Gear, mod: Modification, deviations, phase):
    """The errors as moved geometry of the exact path (:func:`topomod.model.deviations.exact_arguments`)."""
    return exact_arguments(gear, mod, deviations, phase)


def _errors_as_gap(gear: Gear, mod: Modification, deviations, phase):
    """The errors as the SPEC section 5 first-order change of the gap before take-up."""
    return mod, {"extra_gap": first_order_gap(gear, deviations, phase)}


#: How each clearance model takes the manufacturing errors (SPEC section 5): name -> (gear, mod, deviations, phase)
#: -> (modification, keyword arguments of its clearance function).  `paper` has no error terms.
ERROR_PATHS = {EXACT: _errors_as_geometry, CONSISTENT: _errors_as_gap}


def clearance_with_errors(gear: Gear, mod: Modification, phase, deviations, model: str, *,
                          closing_angles: bool = False, **clearance_kwargs) -> Clearance:
    """Clearance at ``phase`` with the errors ``deviations`` (None: none) as the model ``model`` takes them
    (:data:`ERROR_PATHS`).  ``closing_angles``: the exact path also solves every pin's own closing angle
    (``refine_closing``; without it only the pins that set the free angle have one, which is all the free angle,
    the clearances and the loads need).  ``clearance_kwargs`` go to the clearance function."""
    extra = ({"refine_closing": closing_angles} if model == EXACT else {}) | clearance_kwargs
    if deviations is not None and model in ERROR_PATHS:
        mod, terms = ERROR_PATHS[model](gear, mod, deviations, phase)
        extra = terms | extra
    elif deviations is not None and model in CLEARANCE_MODEL_NAMES:
        raise ModelInputError(f"clearance_model = {model!r} has no manufacturing-error terms; allowed with "
                              f"deviations: {', '.join(repr(m) for m in ERROR_PATHS)}")
    return clearance(gear, mod, phase, model=model, **extra)


#: Fractions of the rated output torque between which the torsional stiffness is the secant slope (the
#: Nabtesco catalogue's torsional rigidity b/a: b = half the rated torque, a = the torsion angle from 50 % to
#: 100 % of it).
STIFFNESS_RANGE = (0.5, 1.0)


def _stiffness_torques(rated_output_torque, disc_share):
    """The output torques of :data:`STIFFNESS_RANGE` x the rated output torque [N*mm] and the disc's torques there
    (x ``disc_share``): ``((low, high), (low x share, high x share))``."""
    share = np.asarray(disc_share, float)
    outputs = tuple(f * np.asarray(rated_output_torque, float) for f in STIFFNESS_RANGE)
    return outputs, tuple(output * share for output in outputs)


def flank_stiffness(gear: Gear, material: Material, clr: Clearance, sense: int, *, rated_output_torque, disc_share,
                    hertz, approach, engine: str = "compiled", with_converged: bool = False):
    """Output-side torsional stiffness of one sense, the secant slope of the torque-angle curve between the
    fractions :data:`STIFFNESS_RANGE` of the rated output torque [N*mm/rad], ``batch`` (one disc carries
    ``disc_share`` of the output torque; the free angle and the series play cancel in the slope); with
    ``with_converged`` also whether both wind-up solves converged, ``(slope, converged)``."""
    (low, high), discs = _stiffness_torques(rated_output_torque, disc_share)
    (w_low, ok_low), (w_high, ok_high) = (
        flank_windup(gear, material, clr, disc, sense, hertz=hertz, approach=approach, engine=engine,
                     with_converged=True) for disc in discs)
    slope = bl.secant_stiffness(low, high, w_low, w_high)
    return (slope, ok_low & ok_high) if with_converged else slope


def flank_solves(gear: Gear, material: Material, clr: Clearance, sense: int, *, disc_torque, band_torque,
                 rated_output_torque=None, disc_share=None, hertz, approach, engine: str = "compiled",
                 curvature=None):
    """Every load solve of one sense from one set-up of its flank (:func:`topomod.model.load.load_and_approaches`):
    ``(load, (windup, converged), stiffness)``, bit for bit ``flank_load(.., disc_torque, sense)``,
    ``flank_windup(.., band_torque, sense, with_converged=True)`` [rad] and, with ``rated_output_torque`` [N*mm],
    ``flank_stiffness(.., with_converged=True)`` ``(slope [N*mm/rad], converged)`` (else None), shapes as theirs
    (``batch``: the broadcast of the clearance and each one's torques).  Disc torques [N*mm] > 0, ``()`` or
    ``(S,)``.  ``curvature``: ``topomod.model.load.pin_curvature(gear, clr.phi)`` if the caller has it (both senses
    share it), else None."""
    lever, clearance = _flank(clr, sense)
    torques = [band_torque]
    if rated_output_torque is not None:
        outputs, discs = _stiffness_torques(rated_output_torque, disc_share)
        torques += discs
    load, approaches = load_and_approaches(gear, material, lever, clearance, disc_torque, torques, phi=clr.phi,
                                           hertz=hertz, approach=approach, engine=engine, curvature=curvature)
    (w_band, ok_band), *rest = [(_windup(gear, delta), ok) for delta, ok in approaches]
    stiffness = None
    if rated_output_torque is not None:
        (w_low, ok_low), (w_high, ok_high) = rest
        stiffness = (bl.secant_stiffness(*outputs, w_low, w_high), ok_low & ok_high)
    return load, (w_band, ok_band), stiffness


def torsional_stiffness(gear: Gear, material: Material, clr: Clearance, *, rated_output_torque, disc_share,
                        band, hertz, approach) -> tuple[np.ndarray, np.ndarray]:
    """Output-side slopes of the torque-angle curve per sense, ``batch + (2,)`` each (clockwise, counterclockwise)
    [N*mm/rad]: (torsional stiffness between 50 % and 100 % of the rated output torque, band stiffness from
    zero torque beyond the free angle to the lost-motion band, band x rated output torque).

    One disc carries ``disc_share`` of the output torque, so the wind-up beta_el(share x T) of
    :func:`flank_windup` is read against the output torque T.  The free angle and the series play do not
    change either slope (they shift a whole branch).  NaN where the disc interferes.
    """
    share = np.asarray(disc_share, float)
    band_torque = band * np.asarray(rated_output_torque, float)
    rated_slope, band_slope = [], []
    for sense in SENSES:
        rated_slope.append(flank_stiffness(gear, material, clr, sense, rated_output_torque=rated_output_torque,
                                           disc_share=disc_share, hertz=hertz, approach=approach))
        # from 0+ (the branch starts at the free angle, where beta_el(0) = 0) to the band
        windup = flank_windup(gear, material, clr, band_torque * share, sense, hertz=hertz, approach=approach)
        band_slope.append(bl.secant_stiffness(0.0, band_torque, 0.0, windup))
    bad = clr.interference[..., None]
    return (np.where(bad, np.nan, np.stack(rated_slope, axis=-1)),
            np.where(bad, np.nan, np.stack(band_slope, axis=-1)))


def _mask(result: LoadResult, bad) -> LoadResult:
    """NaN (or False) load results where the design interferes."""
    if not np.any(bad):
        return result
    b1 = bad[..., None]
    return LoadResult(reference_force=np.where(bad, np.nan, result.reference_force),
                      forces=np.where(b1, np.nan, result.forces), contact=np.where(b1, False, result.contact),
                      max_deformation=np.where(bad, np.nan, result.max_deformation),
                      stress=np.where(b1, np.nan, result.stress), residual=np.where(bad, np.nan, result.residual),
                      iterations=result.iterations, converged=result.converged)


def _entry(gear: Gear, material: Material, mod: Modification, **kwargs):
    """The batched entry of :func:`_stage`: arrays once, then cache-sized chunks of samples (model/batch.py)."""
    for name in ("disc_torque", "band_torque", "crank_bearing_clearance", "phase"):
        kwargs[name] = np.asarray(kwargs[name], float)
    if kwargs["crank_circle_radius"] is not None:
        kwargs["crank_circle_radius"] = np.asarray(kwargs["crank_circle_radius"], float)
    args = (gear, material, mod)
    shape = batch_shape(*args, *(v for v in kwargs.values() if isinstance(v, np.ndarray) or
                                 (dataclasses.is_dataclass(v) and not isinstance(v, type))))
    if not shape:
        return _stage(*args, **kwargs)
    return chunked(_stage, shape[0], *args, **kwargs)


def evaluate_stage(gear: Gear, material: Material, mod: Modification, *, disc_torque, band_torque,
                   crank_bearing_clearance=0.0, crank_circle_radius=None, phase=0.0,
                   clearance_model: str = EXACT, hertz: str = "corrected", approach: str = "puttock-thwaite",
                   engine: str = "compiled", **clearance_kwargs) -> StageResult:
    """Evaluate the stage: clearance, load at +-T_c, backlash, lost motion at +-B, with the per-pin arrays.

    Parameters
    ----------
    disc_torque : ``()`` or ``(S,)``
        T_c, torque on one disc for the load distribution [N*mm].
    band_torque : ``()`` or ``(S,)``
        B = band x rated output torque x disc share, disc torque of the lost motion [N*mm].
    phase : ``()`` or ``(S,)``
        Crank phase psi [rad].
    engine : ``"compiled"`` or ``"numpy"``
        Implementation of the load solves (topomod.model.load.ENGINES).  The clearance does not follow it: the
        exact model runs on the default engine of :func:`topomod.model.clearance.clearance` (the compiled kernel),
        the closed forms are numpy.
    clearance_kwargs
        Options of the clearance model (the exact path's ``refine_closing`` is True here: every pin's closing angle).

    Large batches are evaluated in cache-sized chunks of samples (:mod:`topomod.model.batch`).
    """
    return _entry(gear, material, mod, per_pin=True, disc_torque=disc_torque, band_torque=band_torque,
                  deviations=None, crank_bearing_clearance=crank_bearing_clearance,
                  crank_circle_radius=crank_circle_radius, phase=phase, clearance_model=clearance_model, hertz=hertz,
                  approach=approach, engine=engine, rated_output_torque=None, disc_share=None, **clearance_kwargs)


#: Scalar outputs of :func:`stage_outputs`, internal units (rad, N, MPa, count, N*mm/rad): the load outputs of the
#: clockwise sense (+T_c, right flank) unsuffixed, those of the counterclockwise one with ``_counterclockwise``
#: (``output_angle``: the loaded output angle theta(+-T_c) of the torque-angle curve at this phase, negative for
#: the counterclockwise sense); the torsional stiffness only when the rated output torque and the disc share are
#: given.
OUTPUTS = ("free_angle_right", "free_angle_left", "dead_band", "backlash", "lost_motion",
           *(name + suffix for suffix in SENSE_SUFFIXES
             for name in ("teeth_in_contact", "max_contact_force", "max_pin_force", "max_contact_stress",
                          "output_angle")),
           "interference", "converged",
           *("torsional_stiffness" + suffix for suffix in SENSE_SUFFIXES))


def stage_outputs(gear: Gear, material: Material, mod: Modification, *, disc_torque, band_torque,
                  deviations=None, crank_bearing_clearance=0.0, crank_circle_radius=None, phase=0.0,
                  clearance_model: str = CONSISTENT, hertz: str = "corrected",
                  approach: str = "puttock-thwaite", engine: str = "compiled", rated_output_torque=None,
                  disc_share=None) -> dict:
    """Per-sample scalar outputs of the stage (no per-pin arrays kept): the Monte Carlo forward model.

    ``deviations`` (:class:`topomod.model.deviations.Deviations`) enter as the SPEC
    section 5 first-order gap change with the `consistent` model and as moved
    geometry with `exact` (:data:`ERROR_PATHS`).  The load results of both senses are NaN and ``interference``
    True where the disc does not fit; ``converged`` covers the clearance and both load solves.  With
    ``rated_output_torque`` [N*mm] and ``disc_share`` [-] also the torsional stiffness of each sense
    (:func:`flank_stiffness`, NaN where the disc interferes).  Returns a dict of ``batch`` arrays (keys
    :data:`OUTPUTS`); evaluated in cache-sized chunks.  ``engine`` is the implementation of the load solves
    (topomod.model.load.ENGINES: the compiled kernel by default, or the numpy reference).
    """
    return _entry(gear, material, mod, per_pin=False, disc_torque=disc_torque, band_torque=band_torque,
                  deviations=deviations, crank_bearing_clearance=crank_bearing_clearance,
                  crank_circle_radius=crank_circle_radius, phase=phase, clearance_model=clearance_model, hertz=hertz,
                  approach=approach, engine=engine, rated_output_torque=rated_output_torque, disc_share=disc_share)


def _stage(gear: Gear, material: Material, mod: Modification, *, per_pin: bool, disc_torque, band_torque, deviations,
           crank_bearing_clearance, crank_circle_radius, phase, clearance_model, hertz, approach, engine,
           rated_output_torque, disc_share, **clearance_kwargs) -> StageResult | dict:
    """The pipeline on one chunk: :class:`StageResult` with ``per_pin``, else the dict of :data:`OUTPUTS`.  The load
    solves of each sense (T_c, B and, with ``rated_output_torque``, the stiffness's two) come from one
    :func:`flank_solves` call: one set-up and one kernel call per sense."""
    clr = clearance_with_errors(gear, mod, phase, deviations, clearance_model, closing_angles=per_pin,
                                **clearance_kwargs)
    bad = clr.interference
    play = bl.series_play(crank_bearing_clearance, crank_circle_radius)
    rated = dict(rated_output_torque=rated_output_torque, disc_share=disc_share)
    curvature = pin_curvature(gear, clr.phi)  # the contact stress's rho(phi_i), the same for both senses
    solves = [flank_solves(gear, material, clr, s, disc_torque=disc_torque, band_torque=band_torque, **rated,
                           hertz=hertz, approach=approach, engine=engine, curvature=curvature) for s in SENSES]
    loads = [_mask(load, bad) for load, _, _ in solves]
    windups = [windup for _, windup, _ in solves]
    windup = np.where(bad[..., None], np.nan, np.stack([w for w, _ in windups], axis=-1))
    # every solve of the sample converged: the clearance, both load senses and both band wind-ups (a wind-up of an
    # interfering design is masked, NaN, and its flag not read: the loads' flags there are as before)
    windup_ok = windups[0][1] & windups[1][1] | bad
    converged = clr.converged & loads[0].converged & loads[1].converged & windup_ok
    lost = bl.lost_motion(clr.free_angle, windup[..., 0], windup[..., 1], play)
    backlash = bl.backlash(clr.free_angle, play)
    if per_pin:
        return StageResult(clearance=clr, load=loads[0], load_negative=loads[1], windup_band=windup,
                           play=np.asarray(play), backlash=backlash, lost_motion=lost,
                           windup_converged=windup_ok)
    out = {"free_angle_right": clr.free_angle[..., 0], "free_angle_left": clr.free_angle[..., 1],
           "dead_band": clr.dead_band, "backlash": backlash, "lost_motion": lost}
    for suffix, load in zip(SENSE_SUFFIXES, loads):
        out |= {"teeth_in_contact" + suffix: np.where(bad, np.nan, load.teeth_in_contact),
                "max_contact_force" + suffix: load.reference_force,
                "max_pin_force" + suffix: np.where(bad, np.nan, load.max_pin_force),
                "max_contact_stress" + suffix: load.max_stress}
    # the loaded output angle of each sense at this phase, s*(theta_s + beta_el,s(T_c)) + series play (SPEC section 4;
    # the series of the transmission error, topomod.model.transmission), beta_el = delta_max(T_c)/r'_c of the load
    elastic = [load.max_deformation / np.asarray(gear.pitch_radius) for load in loads]
    for suffix, s in zip(SENSE_SUFFIXES, SENSES):
        out["output_angle" + suffix] = bl.torque_angle(s * np.asarray(disc_torque), clr.free_angle, *elastic, play)
    if rated_output_torque is not None:
        for suffix, (_, _, (slope, ok)) in zip(SENSE_SUFFIXES, solves):
            out["torsional_stiffness" + suffix] = np.where(bad, np.nan, slope)
            converged = converged & (ok | bad)
    out |= {"interference": bad, "converged": converged}
    return out
