"""Load distribution among the pins, Li Lixing type (SPEC section 3), and Hertz line contact.

The disc turns rigidly by beta beyond take-up; pin i approaches by
delta_i = l_i*beta = (l_i/r'_c)*delta_max and carries
F_i = F_max*(delta_i - Delta_i)/delta_max where delta_i > Delta_i.  Torque
balance sum F_i*l_i = T_c with delta_max = W_max(F_max) (pin bending taken as
zero, pins in housing grooves) is solved for F_max on the whole batch by a
bracketed Newton iteration in ln F_max with a per-sample convergence flag.

Flow: the set-up that does not depend on the torque (:func:`_prepare_pins`: the loaded pin columns, arms,
clearances, mesh angles, W(F) = alpha*F*(beta - ln F) from rho(phi0)) is made once per flank; the solve
(:func:`_solve_prepared`) then takes an ``(n, K)`` array of disc torques, in one call of the kernel of
:mod:`topomod.model.load_kernel` (or the numpy solver :func:`_solve` per torque); the pin forces, the contact
stress and the residual (:func:`_load_result`) are formed for the first torque only.
:func:`load_distribution` and :func:`elastic_approach` are the one-torque cases; :func:`load_and_approaches` is
the load at T_c and the approaches at further torques of the same flank (the stage's T_c, B and the stiffness's
0.5 and 1.0 x rated torque: topomod.model.evaluate.flank_solves), bit for bit the separate calls; the stage
computes the stress's curvature rho(phi_i) once for both senses (:func:`pin_curvature`).

Contact approach W_max (Puttock & Thwaite, CSIRO National Standards Laboratory
Technical Paper 25, 1969, as used by Li Lixing and the seed):
W = [1/E*]*[F/(pi b)]*[C + ln(16 r_rp |rho| / c^2)], C = 2/3 (one material; with two, each body's logarithm
is weighted by its share of the compliance, :func:`contact_approach`); the
Johnson line-contact form has C = -1.  Half width
c = sqrt((4/pi)*[1/E*]*(F/b)*R*), 1/R* = 1/r_rp - 1/rho, rho signed
(+ concave).  The seed's constant 4.99e-3 (E9) is offered as ``hertz='seed'``.
1/E* = (1-nu_p^2)/E_p + (1-nu_d^2)/E_d is ``Material.compliance`` (2(1-nu^2)/E for
one material, as in SPEC); every formula here takes it from there.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from .batch import batch_size, flatten
from .errors import ConvergenceWarning, ModelInputError, describe
from .load_kernel import solve_torques as kernel_solve_torques
from .params import Gear, Material, choose
from .profile import curvature_radius, curvature_radius_columns
from .stage import APPROACH_NAMES, HERTZ_NAMES

__all__ = ["HERTZ_CONSTANTS", "APPROACHES", "ENGINES", "reduced_radius", "half_width", "contact_approach",
           "contact_stress", "LoadResult", "load_distribution", "elastic_approach",
           "load_and_approaches", "pin_curvature"]


def _corrected_c2_per_force(compliance, face_width, r_star):
    """c^2/F for the corrected constant: (4/pi)*[1/E*]*R*/b [mm^2/N]."""
    return (4.0 / np.pi) * compliance * r_star / face_width


def _seed_c2_per_force(compliance, face_width, r_star):
    """c^2/F for the seed's c = 4.99e-3*sqrt([1/E*]*(F/b)*2*rho*r/(rho + r)) (E9) [mm^2/N]."""
    return 4.99e-3**2 * compliance * 2.0 * r_star / face_width


#: Constant in the contact half width c (SPEC section 3, E9); names and order from topomod.model.stage.HERTZ_NAMES.
HERTZ_CONSTANTS = dict(zip(HERTZ_NAMES, (_corrected_c2_per_force, _seed_c2_per_force), strict=True))

#: Constant C added to ln(16 r_rp rho / c^2) in the approach W_max; names from topomod.model.stage.APPROACH_NAMES.
APPROACHES = dict(zip(APPROACH_NAMES, (2.0 / 3.0, -1.0), strict=True))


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
            * (const + _radius_term(material.pin_share, pin_radius, rho) - np.log(c**2)))


def _radius_term(pin_share, pin_radius, rho) -> np.ndarray:
    """The bodies' logarithms of the approach, each weighted by its share of the compliance:
    ln 16 + 2 w_p ln r_rp + 2 (1 - w_p) ln|rho|, which is ln(16 r_rp |rho|) for one material (w_p = 1/2).

    Johnson (Contact Mechanics, 1985, eq. 5.36) gives the approach of two elastic cylinders body by body,
    k_i F/(pi b) (C + 2 ln(4 R_i/c)) with k_i = (1 - nu_i^2)/E_i; their sum is (1/E*) F/(pi b) (C + this term -
    ln c^2)."""
    return np.log(16.0) + 2.0 * (pin_share * np.log(pin_radius) + (1.0 - pin_share) * np.log(np.abs(rho)))


def contact_stress(force, face_width, material: Material, r_star) -> np.ndarray:
    """Hertz stress sigma_H = sqrt(F*E*/(pi*b*R*)) [MPa]; for one material sqrt(F*E/(2*pi*(1-nu^2)*b*R*))."""
    return _contact_stress(force, material.compliance, face_width, r_star)


def _contact_stress(force, compliance, face_width, r_star) -> np.ndarray:
    """:func:`contact_stress` with the compliance 1/E* [1/MPa] as an array (broadcast elementwise) [MPa]."""
    return np.sqrt(np.maximum(force, 0.0) / (np.pi * compliance * face_width * r_star))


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
        top = np.max(np.where(self.contact, self.stress, 0.0), axis=-1)
        return np.where(np.isnan(self.reference_force), np.nan, top)

    def pin_range(self):
        """(first, last) pin index in contact, -1 where none; shape ``batch`` each."""
        idx = np.arange(self.contact.shape[-1])
        any_ = np.any(self.contact, axis=-1)
        first = np.where(any_, np.argmax(self.contact, axis=-1), -1)
        last = np.where(any_, idx[-1] - np.argmax(self.contact[..., ::-1], axis=-1), -1)
        return first, last


#: Samples per block of the load solve: small enough to keep the per-pin arrays in cache.
CHUNK = 4096

#: Implementations of the solve: the compiled kernel of :mod:`topomod.model.load_kernel` (the default) and the
#: numpy solver :func:`_solve`, the reference it is tested against.
ENGINES = ("compiled", "numpy")

#: A Newton step in ln F_max below this ends the iteration (the error left is of order its square).
STEP_TOL = 1e-8


def _solve(unit, lev, clr, torque, alpha, beta, tol, max_iter):
    """Bracketed Newton in x = ln F_max on ``(n, P)`` arrays; returns x, iterations, converged.

    The pins are sorted by the approach at which they start to carry load,
    tau_i = Delta_i/(l_i/r'_c); with k pins in contact at approach delta the
    stiffness sum is G(delta) = delta*A_k - B_k (cumulative sums over the sorted
    pins), so one residual costs a comparison and two gathers per pin.  h is
    increasing in x; the bracket starts at every pin in contact with zero
    clearance (h <= 0) and grows until h > 0.
    """
    n, pins = lev.shape
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(lev > 0, clr / unit, np.inf)
    order = np.argsort(tau, axis=-1)
    rows = np.arange(n)[:, None]
    tau = tau[rows, order]
    big_a = np.zeros((n, pins + 1))
    big_b = np.zeros((n, pins + 1))
    np.cumsum((unit * lev)[rows, order], axis=-1, out=big_a[:, 1:])
    np.cumsum((np.where(lev > 0, clr, 0.0) * lev)[rows, order], axis=-1, out=big_b[:, 1:])
    flat_a, flat_b = big_a.ravel(), big_b.ravel()
    base = np.arange(n) * (pins + 1)

    def residual(x, idx=slice(None)):
        """h(x) = F*G(W)/W - T_c and dh/dx for the rows ``idx``."""
        force = np.exp(x)
        w = alpha[idx] * force * (beta[idx] - x)
        dw = w - alpha[idx] * force  # dW/dx
        k = base[idx] + np.count_nonzero(tau[idx] < w[:, None], axis=-1)
        a_k, b_k = flat_a[k], flat_b[k]
        g = w * a_k - b_k
        ratio = force / w  # F/W
        return ratio * g - torque[idx], (ratio - ratio * dw / w) * g + ratio * a_k * dw

    lo = np.log(torque / big_a[:, -1])  # h(lo) <= 0: every pin in contact with zero clearance
    hi = lo + np.log(1.5)
    h_hi, _ = residual(hi)
    for _ in range(200):
        grow = h_hi <= 0
        if not grow.any():
            break
        lo = np.where(grow, hi, lo)
        hi = np.where(grow, hi + np.log(2.0), hi)
        h_hi, _ = residual(hi)
    x = 0.5 * (lo + hi)
    done = np.zeros(n, bool)
    iterations = np.zeros(n, int)
    active = np.arange(n)  # rows still iterating: the batch does not wait for its slowest sample
    for _ in range(max_iter):
        xa = x[active]
        h, dh = residual(xa, active)
        solved = np.abs(h) <= tol * torque[active]
        la = np.where(h < 0, xa, lo[active])
        ha = np.where(h > 0, xa, hi[active])
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = xa - h / dh
        bad = ~np.isfinite(newton) | (newton < la) | (newton > ha)
        new = np.where(bad, 0.5 * (la + ha), newton)
        iterations[active] += 1
        # Newton converges quadratically: after a step below STEP_TOL the error is ~STEP_TOL^2
        finished = solved | (~bad & (np.abs(new - xa) < STEP_TOL)) | (ha - la < tol)
        x[active] = np.where(solved, xa, new)
        lo[active], hi[active] = la, ha
        done[active[finished]] = True
        active = active[~finished]
        if active.size == 0:
            break
    return x, iterations, done


def _disc_torque(torque) -> np.ndarray:
    """The disc torque as a float array, refused unless > 0 [N*mm]."""
    torque = np.asarray(torque, float)
    if np.any(~(torque > 0)):
        raise ModelInputError(f"disc torque = {describe(torque)} N*mm must be > 0")
    return torque


def _prepare_torques(gear: Gear, material: Material, lever, clearance, torques, phi, hertz, approach, curvature=None):
    """:func:`_prepare` for K disc torques: the set-up, which does not depend on the torque, once, and the torques as
    the ``(n, K)`` array ``torques`` [N*mm] (the batch is the broadcast of the geometry and every torque);
    ``curvature`` as in :func:`load_and_approaches`."""
    choose(hertz, HERTZ_CONSTANTS, "hertz")
    choose(approach, APPROACHES, "approach")
    torques = [_disc_torque(t) for t in torques]
    p = _prepare_pins(gear, material, lever, clearance, phi, hertz, approach, *(t.shape for t in torques),
                      curvature=curvature)
    p["torques"] = np.stack([flatten(t, p["batch"]) for t in torques], axis=-1)
    return p


def _prepare(gear: Gear, material: Material, lever, clearance, torque, phi, hertz, approach):
    """Flatten the batch, keep the pin columns any sample loads, and set up W(F) = alpha*F*(beta - ln F); the disc
    torque T_c [N*mm] as ``torque`` ``(n,)`` (and ``torques`` ``(n, 1)``)."""
    p = _prepare_torques(gear, material, lever, clearance, (torque,), phi, hertz, approach)
    p["torque"] = p["torques"][:, 0]
    return p


def _prepare_pins(gear: Gear, material: Material, lever, clearance, phi, hertz, approach, *torque_shapes,
                  curvature=None):
    """The torque-free set-up of the solve on the batch broadcast from the arguments and ``torque_shapes``: the pin
    columns any sample loads (``columns``), per-pin ``(n, P)`` arms ``lev`` [mm], ``unit`` = l_i/r'_c [-],
    clearances ``clr`` [mm] (inf: no part), mesh angles ``phi`` [rad], and W(F) = alpha*F*(beta - ln F) per sample
    ``(n,)``: ``alpha`` [mm/N], ``beta`` [-] (W in mm, F in N); ``geometry_batch``, the batch without the torques;
    ``rho``, the given ``curvature`` on the columns ``(n, P)`` [mm] (None: :func:`_pin_stress` computes it).
    ``hertz``, ``approach``: names the caller checked."""
    const = APPROACHES[approach]
    lever = np.asarray(lever, float)
    clearance = np.asarray(clearance, float)
    phi = np.asarray(phi, float)
    zp = lever.shape[-1]
    gear_params = (gear.pin_circle_radius, gear.pin_radius, gear.eccentricity, gear.face_width)
    curvature = None if curvature is None else np.asarray(curvature, float)
    geometry_batch = np.broadcast_shapes(lever.shape[:-1], clearance.shape[:-1], phi.shape[:-1],
                                         *(np.shape(v) for v in gear_params), np.shape(material.compliance),
                                         () if curvature is None else curvature.shape[:-1])
    batch = np.broadcast_shapes(geometry_batch, *torque_shapes)
    size = batch_size(batch)
    flat = lambda v: flatten(v, batch)
    flat2 = lambda v: flatten(v, batch, v.shape[-1:], dtype=None)  # per-pin columns, dtype kept
    usable = np.isfinite(clearance) & np.isfinite(lever) & (lever > 0)
    columns = np.flatnonzero(usable.reshape(-1, zp).any(axis=0))
    if columns.size == 0:
        raise ModelInputError("no pin of the loaded flank has a positive force arm")
    usable = flat2(_take_columns(usable, columns))
    rp, r_rp, ecc, width = (flat(v) for v in gear_params)
    k1 = flat(gear.k1)
    compliance = flat(material.compliance)
    lev = np.where(usable, flat2(_take_columns(lever, columns)), 0.0)
    profile = dict(pins=gear.pins, teeth=gear.teeth, k1_definition=gear.k1_definition)  # curvature_radius_columns
    rho_ref = curvature_radius_columns(np.arccos(k1)[:, None], pin_circle_radius=rp[:, None],
                                       pin_radius=r_rp[:, None], eccentricity=ecc[:, None],
                                       **profile)[:, 0]  # the simple method: rho(phi0)
    c2f = HERTZ_CONSTANTS[hertz](compliance, width, reduced_radius(r_rp, rho_ref))
    return dict(batch=batch, geometry_batch=geometry_batch, size=size, zp=zp, columns=columns, lev=lev,
                unit=lev / flat(gear.pitch_radius)[:, None],
                clr=np.where(usable, flat2(_take_columns(clearance, columns)), np.inf),
                phi=flat2(_take_columns(phi, columns)),
                rho=None if curvature is None else flat2(_take_columns(curvature, columns)),
                alpha=compliance / (np.pi * width),
                beta=const + _radius_term(flat(material.pin_share), r_rp, rho_ref) - np.log(c2f),
                compliance=compliance, width=width,
                pin_circle_radius=rp, pin_radius=r_rp, eccentricity=ecc, profile=profile)


def _column_index(columns):
    """The sorted pin indices ``columns`` as a slice where they are contiguous (much cheaper than fancy indexing)."""
    if columns[-1] - columns[0] + 1 == columns.size:
        return slice(columns[0], columns[-1] + 1)
    return columns


def _take_columns(v, columns) -> np.ndarray:
    """``v[..., columns]`` in the memory order of ``v`` (row-major for the clearance's arrays): a view where the
    columns are contiguous, else np.take (fancy indexing would give a column-major copy, which the kernel copies
    again and numpy's ufuncs read more slowly)."""
    index = _column_index(columns)
    return v[..., index] if isinstance(index, slice) else np.take(v, index, axis=-1)


def _approach_at(p, x, sl=slice(None)) -> np.ndarray:
    """delta_max = W(F_max) = alpha*F_max*(beta - ln F_max) [mm] of the samples ``sl`` at x = ln F_max."""
    return p["alpha"][sl] * np.exp(x) * (p["beta"][sl] - x)


def _pin_forces(p, x, sl) -> np.ndarray:
    """Pin forces F_i = F_max*(delta_i - Delta_i)/delta_max [N] of the samples ``sl`` at x = ln F_max, by numpy."""
    force, w = np.exp(x), _approach_at(p, x, sl)
    excess = p["unit"][sl] * w[:, None] - p["clr"][sl]
    return np.where(excess > 0, force[:, None] * excess / w[:, None], 0.0)


def _solve_chunks(p, torque, tol, max_iter, per_chunk=None):
    """Run :func:`_solve` at the disc torques ``torque`` ``(n,)`` on cache-sized chunks; ``per_chunk(sl, x)`` adds
    per-pin results."""
    size = p["size"]
    x = np.empty(size)
    iterations = np.empty(size, int)
    done = np.empty(size, bool)
    for start in range(0, size, CHUNK):
        sl = slice(start, start + CHUNK)
        x[sl], iterations[sl], done[sl] = _solve(p["unit"][sl], p["lev"][sl], p["clr"][sl], torque[sl],
                                                 p["alpha"][sl], p["beta"][sl], tol, max_iter)
        if per_chunk is not None:
            per_chunk(sl, x[sl])
    return x, iterations, done


def _solve_prepared(p, tol, max_iter, engine, forces: bool):
    """Every torque column of ``p["torques"]`` ``(n, K)`` from the one set-up ``p``: x = ln F_max, iterations and
    converged, each ``(n, K)``, and, if ``forces``, the pin forces and their Hertz stress of the column 0, ``(n, P)``
    each [N, MPa] (else None, None).  ``engine`` "compiled": one call of the kernel for all columns (the pins sorted
    once per sample); "numpy": :func:`_solve_chunks` per column.  Bit for bit the separate solves of each column."""
    torques = p["torques"]
    if engine == "compiled":
        x, iterations, done, pin_forces = kernel_solve_torques(
            p["unit"], p["lev"], p["clr"], torques, p["alpha"], p["beta"], tol=tol, max_iter=max_iter,
            step_tol=STEP_TOL, force_column=0 if forces else None)
        stress = _pin_stress(p, pin_forces, slice(None)) if forces else None
    else:
        x, iterations, done, pin_forces, stress = _solve_numpy(p, tol, max_iter, forces)
    for k in range(torques.shape[1]):  # one warning per torque, as from separate solves
        _warn_unconverged(done[:, k], max_iter)
    return x, iterations, done, pin_forces, stress


def _solve_numpy(p, tol, max_iter, forces: bool):
    """:func:`_solve_prepared` by the numpy solver, :func:`_solve_chunks` per torque column."""
    torques = p["torques"]
    pin_forces = np.empty(p["lev"].shape) if forces else None
    stress = np.empty(p["lev"].shape) if forces else None

    def per_pin(sl, x):
        pin_forces[sl] = _pin_forces(p, x, sl)
        stress[sl] = _pin_stress(p, pin_forces[sl], sl)

    runs = [_solve_chunks(p, torques[:, k], tol, max_iter, per_pin if forces and k == 0 else None)
            for k in range(torques.shape[1])]
    x, iterations, done = (np.stack(v, axis=-1) for v in zip(*runs))
    return x, iterations, done, pin_forces, stress


def _warn_unconverged(done, max_iter):
    if not done.all():
        warnings.warn(f"load distribution did not converge in {max_iter} iterations for "
                      f"{int((~done).sum())} of {done.size} samples", ConvergenceWarning, stacklevel=4)


def _pin_stress(p, forces, sl):
    """Hertz stress [MPa] of the pin forces ``forces`` of the samples ``sl``, R*_i from rho(phi_i) (the given
    curvature, else the standard profile's, :func:`topomod.model.profile.curvature_radius`)."""
    r_rp = p["pin_radius"][sl, None]
    if p["rho"] is not None:
        rho = p["rho"][sl]
    else:
        rho = curvature_radius_columns(p["phi"][sl], pin_circle_radius=p["pin_circle_radius"][sl, None],
                                       pin_radius=r_rp, eccentricity=p["eccentricity"][sl, None], **p["profile"])
    return _contact_stress(forces, p["compliance"][sl, None], p["width"][sl, None], reduced_radius(r_rp, rho))


def elastic_approach(gear: Gear, material: Material, lever, clearance, torque, *, phi,
                     hertz: str = "corrected", approach: str = "puttock-thwaite", tol: float = 1e-12,
                     max_iter: int = 60, engine: str = "compiled"):
    """delta_max = W_max(F_max) of the load distribution [mm] and the convergence flag, shape ``batch``.

    The same solve as :func:`load_distribution` without the per-pin results
    (for the elastic wind-up beta_el = delta_max/r'_c of SPEC section 4).
    """
    choose(engine, dict.fromkeys(ENGINES), "engine")
    p = _prepare(gear, material, lever, clearance, torque, phi, hertz, approach)
    x, _, done, _, _ = _solve_prepared(p, tol, max_iter, engine, forces=False)
    return _approach_at(p, x[:, 0]).reshape(p["batch"]), done[:, 0].reshape(p["batch"])


def load_distribution(gear: Gear, material: Material, lever, clearance, torque, *, phi,
                      hertz: str = "corrected", approach: str = "puttock-thwaite",
                      tol: float = 1e-12, max_iter: int = 60, engine: str = "compiled") -> LoadResult:
    """Solve the load distribution of SPEC section 3 on the whole batch.

    Parameters
    ----------
    lever : array ``batch + (z_p,)``
        Force arm |l_i| of the pins of the loaded flank, 0 (or NaN) for the others [mm].
    clearance : array ``batch + (z_p,)``
        Clearance after take-up Delta_i [mm]; NaN or inf excludes a pin.
    torque : array ``()`` or ``(S,)``
        Disc torque T_c > 0 [N*mm].
    phi : array ``(z_p,)`` or ``batch + (z_p,)``
        Mesh angles of the pins [rad]: the curvature rho(phi_i) of the standard
        profile gives the contact stress; W_max uses rho(phi0) (the simple method).
    engine : ``"compiled"`` or ``"numpy"``
        The Newton in F_max and the pin forces by the numba kernel of :mod:`topomod.model.load_kernel`
        (the same steps per sample; benchmarks/load.py prints its speed against this module's numpy
        solver) or by the numpy solver, the reference it is tested against.  The set-up, the stress and
        the residual are numpy in both.
    """
    choose(engine, dict.fromkeys(ENGINES), "engine")
    p = _prepare(gear, material, lever, clearance, torque, phi, hertz, approach)
    x, iterations, done, forces_c, stress_c = _solve_prepared(p, tol, max_iter, engine, forces=True)
    return _load_result(p, x[:, 0], iterations[:, 0], done[:, 0], forces_c, stress_c)


def load_and_approaches(gear: Gear, material: Material, lever, clearance, torque, approach_torques=(), *, phi,
                        hertz: str = "corrected", approach: str = "puttock-thwaite", tol: float = 1e-12,
                        max_iter: int = 60, engine: str = "compiled", curvature=None):
    """:func:`load_distribution` at ``torque`` and :func:`elastic_approach` at each of ``approach_torques`` (disc
    torques [N*mm], ``()`` or ``(S,)`` each) on the same pins, from one set-up and (``engine="compiled"``) one
    kernel call: ``(LoadResult, ((delta_max, converged), ...))``, delta_max [mm] and converged ``batch`` per
    approach torque, bit for bit the separate calls (each on its own batch: the broadcast of the arguments and its
    torque; the solve runs on the broadcast of all).
    ``curvature``: rho(phi_i) of the pins [mm], ``batch + (z_p,)``, exactly :func:`pin_curvature` ``(gear, phi)``,
    if the caller has it (the two senses of a stage share it); None: computed here.
    """
    choose(engine, dict.fromkeys(ENGINES), "engine")
    p = _prepare_torques(gear, material, lever, clearance, (torque, *approach_torques), phi, hertz, approach,
                         curvature)
    x, iterations, done, forces_c, stress_c = _solve_prepared(p, tol, max_iter, engine, forces=True)
    batch = p["batch"]
    # each result on the batch of its own torque with the geometry, as from its separate call
    own = [_own_batch(p, t) for t in (torque, *approach_torques)]
    load = _load_result(p, x[:, 0], iterations[:, 0], done[:, 0], forces_c, stress_c)
    load = LoadResult(**{f.name: _on_batch(getattr(load, f.name), batch, own[0]) for f in dataclasses.fields(load)})
    approaches = tuple((_on_batch(_approach_at(p, x[:, k]).reshape(batch), batch, own[k]),
                        _on_batch(done[:, k].reshape(batch), batch, own[k])) for k in range(1, x.shape[1]))
    return load, approaches


def _own_batch(p, torque) -> tuple:
    """The batch of a separate solve at ``torque``: the geometry's broadcast with the torque's shape."""
    return np.broadcast_shapes(p["geometry_batch"], np.shape(torque))


def _on_batch(v, batch, own) -> np.ndarray:
    """``v`` of shape ``batch + trailing`` on the batch ``own`` it broadcasts from: the first row of each axis
    ``own`` broadcasts (its rows are the same solve on the same inputs, so the same bits)."""
    if own == batch:
        return v
    lead = len(batch) - len(own)
    return v[(0,) * lead + tuple(slice(None) if o == b else slice(0, 1) for o, b in zip(own, batch[lead:]))]


def pin_curvature(gear: Gear, phi) -> np.ndarray:
    """rho(phi_i) of the standard profile at the pins' mesh angles ``phi`` ``(z_p,)`` or ``batch + (z_p,)`` [mm]: the
    curvature of the contact stress (:func:`topomod.model.profile.curvature_radius`, the same bits as the load's
    own), to compute once for both senses (``curvature`` of :func:`load_and_approaches`)."""
    return curvature_radius(gear, phi)


def _load_result(p, x, iterations, done, forces_c, stress_c) -> LoadResult:
    """The :class:`LoadResult` of the torque column 0 of ``p`` from its solve ``(n,)`` and its pin forces and stress
    on the loaded columns ``(n, P)``: the per-pin arrays back on all z_p pins, the residual."""
    force_ref = np.exp(x)
    w = _approach_at(p, x)
    res = np.sum(forces_c * p["lev"], axis=-1) - p["torques"][:, 0]
    columns, size, zp, batch = _column_index(p["columns"]), p["size"], p["zp"], p["batch"]
    forces = np.zeros((size, zp))
    stress = np.zeros((size, zp))
    contact = np.zeros((size, zp), bool)
    forces[:, columns], stress[:, columns], contact[:, columns] = forces_c, stress_c, forces_c > 0
    shape2 = batch + (zp,)
    return LoadResult(reference_force=force_ref.reshape(batch), forces=forces.reshape(shape2),
                      contact=contact.reshape(shape2), max_deformation=w.reshape(batch),
                      stress=stress.reshape(shape2), residual=res.reshape(batch),
                      iterations=iterations.reshape(batch), converged=done.reshape(batch))
