"""Exact clearance by point-to-profile distance, the oracle of the closed forms (SPEC section 2).

The modified profile is closed as SPEC section 2 defines it: where two pieces
leave a gap (the root junction, relief steps) a straight segment closes it;
where they overlap (the tip junction, for a rotation Delta-delta > 0) the
inner envelope is kept, both pieces cut at their crossing.

Every tooth of the nominal modified disc is symmetric about its tip axis and
about its root axes (the per-flank rotation and the mirrored relief keep that
symmetry), so the profile is invariant under the dihedral group of the z_c
teeth.  A pin centre is therefore folded into the fundamental wedge between the
root axis (clockwise angle 0) and the tip axis of tooth 1 (angle -pi/z_c); the
nearest point of the whole closed profile to any point in that wedge lies on
the part of the profile in the wedge (reflection about a wedge boundary never
increases the distance to the side the point is on).  That part is: the right
flank of tooth 1 from its root cut phi_lo to its tip cut phi_hi, made of up
to three smooth pieces (root relief, working segment, tip relief), the relief
steps between them, and half of the root (and, without overlap, tip) closing
segment.  The gap of a pin is its distance to that part minus the pin radius;
the global minimum over the whole profile is never larger than the minimum over
the window |t - t_i| <= pi of SPEC section 2, and equal to it in practice
because the nearest point is on the pin's own tooth space.  Tooth pitch errors
(``tooth_rotation``) break the symmetry between teeth but not that of each tooth
about its tip axis: each pin is then measured against the two teeth around its
tooth space, each turned by its own error and reflected about its own tip axis
only (:func:`_fold_to_teeth`).

Nearest points on a smooth piece: bounded Newton on the derivative of the
squared distance, safeguarded by bisection, on a compressed list of only the
(sample, pin, piece) triples whose minimum is interior.  Take-up: Newton on the
free angle theta of each sense with the slope |l_i|, until the smallest
clearance of the flank is below ``tol``.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

from . import mesh
from .batch import batch_shape, batch_size, flatten
from .errors import ConvergenceWarning, GeometryError, ModelInputError, describe
from .params import K1_DEFINITIONS, Gear, Modification
from .profile import curve
from .relief import SEGMENT_TOL, fit_relief
from .takeup import Clearance, flank_minimum

__all__ = ["ClosedProfile", "Teeth", "close_profile", "tooth_profiles", "pin_gaps", "exact_clearance"]

#: The take-up of a flank is settled when its smallest clearance is below this [mm] (``tol`` of exact_clearance).
TAKE_UP_TOL = 1e-11

#: Iteration cap of the take-up of each flank (``max_iter`` of exact_clearance).
TAKE_UP_ITERATIONS = 30

#: Secant iterations for the closing angle of every pin (refine_closing); a pin still 1e-8 mm off is NaN.
CLOSING_ITERATIONS = 10

#: Newton on the nearest-point parameter stops after a step below this [rad]: the step just taken
#: leaves an error of order step^2 (quadratic convergence), ~1e-14 rad, ~1e-20 mm on the distance.
PARAM_TOL = 1e-7


@dataclass(frozen=True)
class ClosedProfile:
    """The right flank of tooth 1 of the closed modified profile; arrays have a leading axis ``(S,)``."""

    radius: np.ndarray
    """Pin-circle radius of the generating motion r_p + Delta-r_p [mm]."""
    eccentricity: np.ndarray
    """a [mm]."""
    k1: np.ndarray
    """K1' of the generating motion [-]."""
    ratio: float
    """i_H [-]."""
    rotation: np.ndarray
    """Per-flank rotation Delta-delta [rad]."""
    base: np.ndarray
    """Constant offset r_rp + Delta-r_rp [mm]."""
    kappa: np.ndarray
    """Relief exponent [1/rad] (1 where there is no relief)."""
    coef: np.ndarray
    """Relief coefficients (c0, M1, M2) of each piece, ``(S, 3, 3)`` [mm]."""
    lo: np.ndarray
    """Start of each piece in phi, ``(S, 3)`` [rad]."""
    hi: np.ndarray
    """End of each piece in phi, ``(S, 3)`` [rad]; a piece with hi <= lo is absent."""
    ends: np.ndarray
    """Point and tangent (x, y, x', y') at both ends of each piece, ``(S, 3, 2, 4)``."""
    segments: np.ndarray
    """Closing segments (root half, tip half, step phi1, step phi2) as (ax, ay, bx, by), ``(S, 4, 4)`` [mm]."""
    segment_valid: np.ndarray
    """Which closing segments exist, ``(S, 4)``."""
    half_tooth: float
    """pi/z_c [rad]."""
    cut: np.ndarray
    """(phi_lo, phi_hi), root and tip cut of the right flank, ``(S, 2)`` [rad]."""

    @property
    def valid(self) -> np.ndarray:
        """Which pieces exist, ``(S, 3)``."""
        return self.hi > self.lo


def _piece_point(prof_cols, phi, coef, derivatives):
    """Right-flank point of one relief piece at ``phi`` (arrays broadcast elementwise)."""
    radius, ecc, k1, ratio, rotation, base, kappa = prof_cols
    c0, big1, big2 = coef
    up = np.exp(kappa * (phi - np.pi))
    down = np.exp(-kappa * phi)
    offset = base + c0 + big1 * up + big2 * down
    d1 = kappa * (big1 * up - big2 * down)
    d2 = kappa**2 * (big1 * up + big2 * down)
    return curve(phi, radius=radius, eccentricity=ecc, k1=k1, ratio=ratio, offset=offset, d_offset=d1,
                 dd_offset=d2, rotation=rotation, derivatives=derivatives)


def close_profile(gear: Gear, mod: Modification) -> ClosedProfile:
    """Build the closed right flank of tooth 1 for the whole batch (SPEC section 2, exact definition).

    Steps: the generating motion and offset of every sample (:func:`_generating_motion`), the
    relief coefficients of the three pieces (:func:`_relief_pieces`), the root and tip cuts of the
    flank (:func:`_flank_cuts`), the parameter range of each piece (:func:`_piece_limits`), the
    end points of the pieces (:func:`_piece_ends`) and the closing segments (:func:`_closing_segments`).
    """
    batch = batch_shape(gear, mod)
    motion = _generating_motion(gear, mod, batch)
    kappa, coef, phi1, phi2 = _relief_pieces(mod, batch)
    w = np.pi / gear.teeth
    phi_lo, phi_hi = _flank_cuts(motion, kappa, coef, phi1, phi2, w)
    lo, hi = _piece_limits(phi_lo, phi_hi, phi1, phi2, has_relief=mod.relief is not None)
    ends = _piece_ends(motion, kappa, coef, lo, hi)
    valid = hi > lo
    segments, seg_valid = _closing_segments(ends, valid, w)
    return ClosedProfile(radius=motion["radius"], eccentricity=motion["ecc"], k1=motion["k1"], ratio=motion["ratio"],
                         rotation=motion["rotation"], base=motion["base"], kappa=kappa, coef=coef, lo=lo, hi=hi,
                         ends=ends, segments=segments, segment_valid=seg_valid, half_tooth=w,
                         cut=np.column_stack([phi_lo, phi_hi]))


def _generating_motion(gear: Gear, mod: Modification, batch: tuple) -> dict:
    """The generating motion and constant offset of each sample, ``(S,)`` each (S = 1 for ``batch = ()``).

    radius r_p + Delta-r_p and eccentricity a [mm], K1' of the shifted motion [-], per-flank rotation
    Delta-delta [rad], base offset r_rp + Delta-r_rp [mm]; and the ratio i_H (a float).
    """
    flat = lambda v: flatten(v, batch).copy()
    radius = flat(gear.pin_circle_radius + mod.shift)
    k1 = flat(K1_DEFINITIONS[gear.k1_definition](gear.eccentricity, gear.pins, gear.teeth, radius.reshape(batch)))
    return dict(radius=radius, ecc=flat(gear.eccentricity), k1=k1, ratio=gear.ratio, rotation=flat(mod.rotation),
                base=flat(gear.pin_radius + mod.equidistant))


def _relief_pieces(mod: Modification, batch: tuple):
    """Relief of the three pieces (root relief, working segment, tip relief) of each sample.

    Returns kappa ``(S,)`` [1/rad] (1 without relief), the coefficients (c0, M1, M2) of each piece
    ``(S, 3, 3)`` [mm] (zero for the working segment) and the working-segment limits phi1, phi2
    ``(S,)`` [rad] (0 and pi without relief).
    """
    size = batch_size(batch)
    coef = np.zeros((size, 3, 3))
    if mod.relief is None:
        return np.ones(size), coef, np.zeros(size), np.full(size, np.pi)
    shape = fit_relief(mod.relief)
    # the nine fields broadcast to the batch at once: (S, 9) = root (c0, M1, M2), tip (c0, M1, M2), kappa, phi1, phi2
    fields = np.broadcast_arrays(*(np.asarray(v, float) for v in (*shape.root, *shape.tip, shape.kappa, shape.phi1,
                                                                   shape.phi2)))
    table = np.broadcast_to(np.stack(fields, axis=-1), batch + (9,)).reshape(size, 9)
    coef[:, 0, :], coef[:, 2, :] = table[:, 0:3], table[:, 3:6]
    return table[:, 6].copy(), coef, table[:, 7].copy(), table[:, 8].copy()


def _flank_point(ratio):
    """The right flank with the piecewise relief as ``f(phi, *args, derivatives=0)`` for the crossing search:
    ``(x, y)``, or ``(x, y, x', y')`` with ``derivatives=1``.

    args = radius, eccentricity, K1', rotation, base, kappa, phi1, phi2, then the root and the tip
    coefficients (c0, M1, M2), each ``(n,)``; ``phi`` ``(n,)`` [rad].
    """
    def flank(phi, *args, derivatives=0):
        radius_, ecc_, k1_, rot_, base_, kappa_, p1, p2, *cf = args
        inside = (phi >= p1 - SEGMENT_TOL) & (phi <= p2 + SEGMENT_TOL)
        below = phi < p1 - SEGMENT_TOL
        c0 = np.where(inside, 0.0, np.where(below, cf[0], cf[3]))
        b1 = np.where(inside, 0.0, np.where(below, cf[1], cf[4]))
        b2 = np.where(inside, 0.0, np.where(below, cf[2], cf[5]))
        return _piece_point((radius_, ecc_, k1_, ratio, rot_, base_, kappa_), phi, (c0, b1, b2), derivatives)

    return flank


def _flank_cuts(motion: dict, kappa, coef, phi1, phi2, w: float):
    """Root cut phi_lo and tip cut phi_hi of the right flank, ``(S,)`` each [rad].

    The flank is cut where it crosses the root axis (clockwise angle 0) or the tip axis (-pi/z_c),
    found by a bracketed root in [0, pi] for the samples whose flank crosses; 0 and pi otherwise.
    Refuses a rotation that turns a flank past the neighbouring axis (GeometryError).
    """
    size = motion["radius"].size
    flank = _flank_point(motion["ratio"])
    args = (motion["radius"], motion["ecc"], motion["k1"], motion["rotation"], motion["base"], kappa, phi1, phi2,
            coef[:, 0, 0], coef[:, 0, 1], coef[:, 0, 2], coef[:, 2, 0], coef[:, 2, 1], coef[:, 2, 2])

    def crossing(axis, keep_sign):
        """phi in [0, pi] where the right flank crosses the axis at clockwise angle ``axis``."""
        ca, sa = np.cos(axis), np.sin(axis)

        def side(phi, *a, slope=False):
            if slope:  # the side and its derivative in phi, for the Newton search
                x, y, dx, dy = flank(phi, *a, derivatives=1)
                return keep_sign * (x * ca - y * sa), keep_sign * (dx * ca - dy * sa)
            x, y = flank(phi, *a)
            return keep_sign * (x * ca - y * sa)

        f0 = side(np.zeros(size), *args)
        f1 = side(np.full(size, np.pi), *args)
        return f0, f1, side

    # tip: keep the side of the tip axis (-w) that holds the right flank: angle > -w
    t0, t1, tip_side = crossing(-w, 1.0)
    # root: keep angle < 0, i.e. x < 0
    r0, r1, root_side = crossing(0.0, -1.0)
    if np.any(t0 <= 0) or np.any(r1 <= 0):
        refuse_rotation(motion["rotation"][(t0 <= 0) | (r1 <= 0)], w)
    phi_hi = np.full(size, np.pi)
    need = t1 < 0
    if need.any():
        phi_hi[need] = _bracketed(tip_side, need, args, size, start=np.pi)
    phi_lo = np.zeros(size)
    need = r0 < 0
    if need.any():
        phi_lo[need] = _bracketed(root_side, need, args, size, start=0.0)
    return phi_lo, phi_hi


def refuse_rotation(rotation, w: float):
    """Raise the GeometryError of a rotation that turns a flank past the neighbouring axis (``w`` = pi/z_c)."""
    raise GeometryError(f"rotation = {describe(rotation)} rad turns a flank past the neighbouring axis; "
                        f"allowed: |rotation| < pi/z_c = {w:.4g} rad")


def _piece_limits(phi_lo, phi_hi, phi1, phi2, *, has_relief: bool):
    """Start lo and end hi in phi of the three pieces, ``(S, 3)`` each [rad], clipped to the cuts.

    A piece with hi <= lo is absent; without relief only the working piece [phi_lo, phi_hi] exists.
    """
    lo = np.stack([phi_lo, np.maximum(phi1, phi_lo), np.maximum(phi2, phi_lo)], axis=1)
    hi = np.stack([np.minimum(phi1, phi_hi), np.minimum(phi2, phi_hi), phi_hi], axis=1)
    if not has_relief:  # one working piece
        lo[:, 0], hi[:, 0], lo[:, 2], hi[:, 2] = phi_lo, phi_lo, phi_hi, phi_hi
    return lo, hi


def _piece_ends(motion: dict, kappa, coef, lo, hi) -> np.ndarray:
    """Point and tangent (x, y, x', y') at both ends of each piece, ``(S, 3, 2, 4)`` [mm, mm/rad]."""
    col3 = lambda v: v[:, None]
    cols = (motion["radius"], motion["ecc"], motion["k1"], motion["ratio"], motion["rotation"], motion["base"], kappa)
    pc = tuple(col3(c) if isinstance(c, np.ndarray) else c for c in cols)
    coef_t = (coef[..., 0], coef[..., 1], coef[..., 2])
    ends = np.empty(lo.shape[:1] + (3, 2, 4))
    for e, at in enumerate((lo, hi)):
        ends[:, :, e, :] = np.stack(_piece_point(pc, at, coef_t, 1), axis=-1)
    return ends


def _closing_segments(ends, valid, w: float):
    """Closing segments (root half, tip half, step phi1, step phi2) as (ax, ay, bx, by) ``(S, 4, 4)`` [mm].

    The root half runs from the first piece's start to the root axis x = 0, the tip half from the
    last piece's end to its projection on the tip axis; a relief step joins the end of one piece to
    the start of the next where both exist.  Returns the segments and which exist, ``(S, 4)``.
    """
    size = ends.shape[0]
    segments = np.zeros((size, 4, 4))
    seg_valid = np.zeros((size, 4), bool)
    first = np.argmax(valid, axis=1)
    last = 2 - np.argmax(valid[:, ::-1], axis=1)
    rows = np.arange(size)
    start = ends[rows, first, 0, :2]
    stop = ends[rows, last, 1, :2]
    segments[:, 0] = np.column_stack([start[:, 0], start[:, 1], np.zeros(size), start[:, 1]])  # root half: to x = 0
    u = np.array([-np.sin(w), np.cos(w)])
    proj = (stop @ u)[:, None] * u
    segments[:, 1] = np.column_stack([stop, proj])  # tip half: to the tip axis
    seg_valid[:, 0] = True
    seg_valid[:, 1] = True
    for k, (left, right) in ((2, (0, 1)), (3, (1, 2))):
        ok = valid[:, left] & valid[:, right]
        segments[:, k] = np.column_stack([ends[:, left, 1, :2], ends[:, right, 0, :2]])
        seg_valid[:, k] = ok
    return segments, seg_valid


#: Iteration cap of the safeguarded Newton search of a flank's crossing with an axis (bisection of
#: [0, pi] to 1e-15 rad alone needs 52 steps; Newton from the crossing's own end takes 3-5).
CROSSING_ITERATIONS = 80


def _bracketed(func, need, args, size, start):
    """Root in [0, pi] of a side function with opposite signs at the ends, for the samples ``need``.

    A Newton iteration from ``start`` (the end next to the crossing), kept inside the bracket by
    bisection, to the tolerance of ``find_root`` (1e-15 rad + 1e-15 relative); ``find_root`` itself
    (Chandrupatla) finishes any sample the cap leaves.  Newton needs a few cheap steps where
    ``find_root`` costs milliseconds of per-call overhead, which the sampler pays per evaluation.
    """
    sub = tuple(a[need] if isinstance(a, np.ndarray) and a.shape == (size,) else a for a in args)
    n = int(need.sum())
    lo, hi = np.zeros(n), np.full(n, np.pi)
    sign_lo = np.sign(func(lo, *sub))
    x = np.full(n, float(start))
    active = np.arange(n)
    for _ in range(CROSSING_ITERATIONS):
        a_sub = tuple(v[active] if isinstance(v, np.ndarray) and v.shape == (n,) else v for v in sub)
        xa = x[active]
        f, df = func(xa, *a_sub, slope=True)
        below = np.sign(f) == sign_lo[active]
        la = np.where(below, xa, lo[active])
        ha = np.where(below, hi[active], xa)
        with np.errstate(divide="ignore", invalid="ignore"):
            newton = xa - f / df
        tol = 1e-15 + 1e-15 * np.abs(xa)
        tiny = np.abs(newton - xa) <= tol
        ok = np.isfinite(newton) & (((newton > la) & (newton < ha)) | tiny)
        x[active] = np.where(ok, np.clip(newton, la, ha), 0.5 * (la + ha))
        lo[active], hi[active] = la, ha
        done = (f == 0.0) | tiny | (ha - la <= 2.0 * tol)
        active = active[~done]
        if active.size == 0:
            return x
    # scipy.optimize is imported here, for the rare samples the cap leaves, and not with the module: it takes
    # 0.3-0.6 s, which every process that evaluates a clearance (topomod evaluate) would otherwise pay
    from scipy.optimize import elementwise

    a_sub = tuple(v[active] if isinstance(v, np.ndarray) and v.shape == (n,) else v for v in sub)
    res = elementwise.find_root(func, (lo[active], hi[active]), args=a_sub,
                                tolerances=dict(xatol=1e-15, xrtol=1e-15))
    x[active] = res.x
    return x


def _fold(cx, cy, half_tooth):
    """Fold points into the wedge between the root axis (0) and the tip axis (-pi/z_c)."""
    r = np.hypot(cx, cy)
    ang = np.arctan2(cx, cy)  # clockwise from +y
    b = np.mod(ang, 2.0 * half_tooth)
    folded = np.where(b > half_tooth, b - 2.0 * half_tooth, -b)
    return r * np.sin(folded), r * np.cos(folded)


def neighbour_teeth(angle, half_tooth: float, teeth: int):
    """The root axis nearest to disc-frame points and the two teeth that meet there (SPEC section 0 numbering).

    ``angle`` is the clockwise angle of the point from +y in the disc frame [rad].  Root axes lie at multiples of
    2 pi/z_c (tooth k spans the clockwise angles [-2k pi/z_c, -2(k-1) pi/z_c]).  Returns the offset u of the point
    from the nearest root axis m, in [-pi/z_c, pi/z_c] [rad], and the 0-based indices of the tooth on its
    counter-clockwise side (whose right flank starts at the axis) and on its clockwise side (whose left flank
    ends there).
    """
    m = np.round(angle / (2.0 * half_tooth))
    right = np.mod(-m, teeth).astype(np.int64)
    return angle - 2.0 * half_tooth * m, right, np.mod(right - 1, teeth)


def _fold_to_teeth(cx, cy, half_tooth, tooth_rotation):
    """Fold points into the wedge once for each of the two teeth around their tooth space, each tooth turned by
    its own rotation; ``(S, 2P)`` each, the first P columns for the counter-clockwise tooth; and the 0-based index
    of the tooth of every column, ``(S, 2P)``.

    Each tooth is the symmetric tooth of the closed profile turned rigidly about O_c by ``tooth_rotation``
    ``(S, z_c)`` [rad].  The point is taken into the frame of that tooth placed as tooth 1 and reflected about
    tooth 1's tip axis only (not about its root axes, which would bring in a copy of the tooth in its
    neighbour's place): its distance to the right flank of tooth 1 is then its distance to the whole turned tooth.
    """
    r = np.hypot(cx, cy)
    u, right, left = neighbour_teeth(np.arctan2(cx, cy), half_tooth, tooth_rotation.shape[-1])
    turn_right = np.take_along_axis(tooth_rotation, right, axis=-1)
    turn_left = np.take_along_axis(tooth_rotation, left, axis=-1)
    folded = np.concatenate([np.abs(u - turn_right + half_tooth), np.abs(u - turn_left - half_tooth)],
                            axis=-1) - half_tooth
    r = np.concatenate([r, r], axis=-1)
    return r * np.sin(folded), r * np.cos(folded), np.concatenate([right, left], axis=-1)


def _segment_d2(px, py, seg):
    """Squared distance from points ``(S, P)`` to segments ``(S, 4)`` of (ax, ay, bx, by), ``(S, P)``."""
    ax, ay, bx, by = (seg[:, k, None] for k in range(4))
    ex, ey = bx - ax, by - ay
    ll = ex * ex + ey * ey
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(np.where(ll > 0, ((px - ax) * ex + (py - ay) * ey) / ll, 0.0), 0.0, 1.0)
    dx, dy = ax + s * ex - px, ay + s * ey - py
    return dx * dx + dy * dy


def _nearest_on_pieces(prof: ClosedProfile, px, py, guess=None, max_iter: int = 40):
    """Squared distance and parameter of the nearest point on each piece, ``(S, P, 3)`` each."""
    e = prof.ends  # (S, 3, 2, 4)
    ex = lambda end, k: e[:, None, :, end, k]
    qx, qy = px[..., None], py[..., None]
    da = 2.0 * ((ex(0, 0) - qx) * ex(0, 2) + (ex(0, 1) - qy) * ex(0, 3))
    db = 2.0 * ((ex(1, 0) - qx) * ex(1, 2) + (ex(1, 1) - qy) * ex(1, 3))
    d2a = (ex(0, 0) - qx) ** 2 + (ex(0, 1) - qy) ** 2
    d2b = (ex(1, 0) - qx) ** 2 + (ex(1, 1) - qy) ** 2
    lo = np.broadcast_to(prof.lo[:, None, :], da.shape)
    hi = np.broadcast_to(prof.hi[:, None, :], da.shape)
    valid = np.broadcast_to(prof.valid[:, None, :], da.shape)
    take_b = d2b < d2a
    best = np.where(take_b, d2b, d2a)
    arg = np.where(take_b, hi, lo)
    interior = valid & (da < 0) & (db > 0)
    best = np.where(valid, best, np.inf)
    idx = np.nonzero(interior)
    if idx[0].size:
        s_idx, p_idx, j_idx = idx
        a, b = lo[idx].copy(), hi[idx].copy()
        ga, gb = 0.5 * da[idx], 0.5 * db[idx]  # g = (P - C).P' at the bracket ends: ga < 0 < gb
        x = guess[idx] if guess is not None else 0.5 * (a + b)
        x = np.where((x > a) & (x < b), x, 0.5 * (a + b))
        cols = (prof.radius[s_idx], prof.eccentricity[s_idx], prof.k1[s_idx], prof.ratio,
                prof.rotation[s_idx], prof.base[s_idx], prof.kappa[s_idx])
        coef = tuple(prof.coef[s_idx, j_idx, c] for c in range(3))
        cx, cy = px[s_idx, p_idx], py[s_idx, p_idx]
        active = np.arange(x.size)
        for _ in range(max_iter):
            sub = lambda v: v[active] if isinstance(v, np.ndarray) else v
            xa = x[active]
            x_, y_, dx_, dy_, ddx_, ddy_ = _piece_point(tuple(sub(c) for c in cols), xa,
                                                       tuple(sub(c) for c in coef), 2)
            rx, ry = x_ - cx[active], y_ - cy[active]
            g = rx * dx_ + ry * dy_
            h = dx_ * dx_ + dy_ * dy_ + rx * ddx_ + ry * ddy_
            left, right = g < 0, g > 0
            aa, bb = np.where(left, xa, a[active]), np.where(right, xa, b[active])
            gaa, gbb = np.where(left, g, ga[active]), np.where(right, g, gb[active])
            with np.errstate(divide="ignore", invalid="ignore"):
                newton = xa - g / h
                # outside the bracket (or at a non-convex point): a regula falsi point kept 5 % inside the
                # bracket, from which Newton converges (a clipped or bisected step can stall next to an end)
                falsi = aa - gaa * (bb - aa) / (gbb - gaa)
            width = bb - aa
            falsi = np.clip(np.where(np.isfinite(falsi), falsi, 0.5 * (aa + bb)), aa + 0.05 * width,
                            bb - 0.05 * width)
            inside = (h > 0) & (newton > aa) & (newton < bb)
            new = np.where(inside, newton, falsi)
            x[active], a[active], b[active], ga[active], gb[active] = new, aa, bb, gaa, gbb
            keep = ~((inside & (np.abs(new - xa) < PARAM_TOL)) | (width < PARAM_TOL) | (g == 0))
            active = active[keep]
            if active.size == 0:
                break
        x_, y_ = _piece_point(cols, x, coef, 0)
        d2 = (x_ - cx) ** 2 + (y_ - cy) ** 2
        best = best.copy()
        arg = arg.copy()
        improve = d2 < best[idx]
        best[idx] = np.where(improve, d2, best[idx])
        arg[idx] = np.where(improve, x, arg[idx])
    return best, arg


@dataclass(frozen=True)
class Teeth:
    """The teeth of a disc whose teeth differ (``pin_gaps``); leading axis ``(S,)``, tooth k = index k - 1."""

    rotation: np.ndarray
    """Clockwise rotation of every tooth about O_c, its pitch error, ``(S, z_c)`` [rad]."""
    profiles: ClosedProfile | None
    """The closed right flank of every tooth, each field ``(S, z_c, ...)`` (:func:`tooth_profiles`), or None where
    all teeth have the profile of the call's ``prof``."""


def tooth_profiles(gear: Gear, mod: Modification, batch: tuple, equidistant, rotation) -> ClosedProfile:
    """The closed right flank of every tooth, with ``equidistant`` [mm] and ``rotation`` [rad] ``(S, z_c)`` added
    to the modification of each tooth: each field ``(S, z_c, ...)`` (one :func:`close_profile` per tooth)."""
    size, teeth = equidistant.shape
    shape = lambda v: v.reshape(batch)
    each = [close_profile(gear, dataclasses.replace(mod, equidistant=mod.equidistant + shape(equidistant[:, k]),
                                                    rotation=mod.rotation + shape(rotation[:, k])))
            for k in range(teeth)]
    each = [p if p.radius.size == size else _expand(p, size) for p in each]
    return ClosedProfile(**{name: np.stack([getattr(p, name) for p in each], axis=1)
                            if isinstance(getattr(each[0], name), np.ndarray) else getattr(each[0], name)
                            for name in ClosedProfile.__dataclass_fields__})


def _select(profiles: ClosedProfile, tooth) -> ClosedProfile:
    """The profile of tooth ``tooth`` ``(S, Q)`` of every sample, as a profile of S*Q samples."""
    rows = np.arange(tooth.shape[0])[:, None]
    pick = lambda v: v[rows, tooth].reshape((-1,) + v.shape[2:]) if isinstance(v, np.ndarray) else v
    return ClosedProfile(**{name: pick(getattr(profiles, name)) for name in ClosedProfile.__dataclass_fields__})


def _profile_distance(prof: ClosedProfile, fx, fy, guess):
    """Squared distance ``(S, P)`` from folded points to the closed flank (pieces, then segments) and the nearest
    parameters on each piece ``(S, P, 3)``."""
    d2, arg = _nearest_on_pieces(prof, fx, fy, guess)
    best = np.min(d2, axis=-1)
    for k in range(4):
        seg_d2 = _segment_d2(fx, fy, prof.segments[:, k, :])
        best = np.where(prof.segment_valid[:, k, None], np.minimum(best, seg_d2), best)
    return best, arg


def pin_gaps(prof: ClosedProfile, cx, cy, pin_radius, guess=None, teeth: Teeth | None = None):
    """Gap of pins with centres (cx, cy) in the disc frame: distance to the closed profile minus radius [mm].

    Parameters
    ----------
    prof : ClosedProfile
        Closed profile, leading axis ``(S,)``.
    cx, cy : array ``(S, P)``
        Pin centres in the disc frame [mm].
    pin_radius : array broadcastable to ``(S, P)``
        Pin radii [mm].
    guess : array ``(S, P, 3)`` or None
        Warm start of the nearest-point parameters on each piece (``(S, 2P, 3)`` with ``teeth``).
    teeth : Teeth or None
        Teeth that differ (pitch errors, per-tooth profiles): the pins are measured against the two teeth around
        their tooth space, each turned by its own rotation and with its own profile (:func:`_fold_to_teeth`),
        instead of folded into one wedge.

    Returns
    -------
    gap : ``(S, P)`` [mm]; params : ``(S, P, 3)`` (``(S, 2P, 3)``) nearest parameters (the next warm start).
    """
    if teeth is None:
        best, arg = _profile_distance(prof, *_fold(cx, cy, prof.half_tooth), guess)
        return np.sqrt(best) - pin_radius, arg
    fx, fy, tooth = _fold_to_teeth(cx, cy, prof.half_tooth, teeth.rotation)
    if teeth.profiles is None:
        best, arg = _profile_distance(prof, fx, fy, guess)
    else:  # every (sample, pin, tooth) its own profile: one sample of a single point each
        flat = lambda v: v.reshape(-1, 1)
        best, arg = _profile_distance(_select(teeth.profiles, tooth), flat(fx), flat(fy),
                                      None if guess is None else guess.reshape(-1, 1, 3))
        best, arg = best.reshape(fx.shape), arg.reshape(fx.shape + (3,))
    best = np.minimum(best[:, :cx.shape[-1]], best[:, cx.shape[-1]:])  # the nearer of the two teeth
    return np.sqrt(best) - pin_radius, arg


def _disc_frame(cx, cy, angle):
    """Rotate crank-frame points counter-clockwise by ``angle`` (the disc turned clockwise by it)."""
    c, s = np.cos(angle), np.sin(angle)
    return cx * c - cy * s, cx * s + cy * c


def exact_clearance(gear: Gear, mod: Modification, phase=0.0, *, tol: float = TAKE_UP_TOL,
                    max_iter: int = TAKE_UP_ITERATIONS, refine_closing: bool = True, pin_dx=0.0, pin_dy=0.0,
                    pin_radius_delta=0.0, disc_dx=0.0, disc_dy=0.0, tooth_rotation=0.0, tooth_equidistant=0.0,
                    tooth_flank_rotation=0.0) -> Clearance:
    """Exact clearance of every pin at crank phase ``phase`` (``()`` or ``(S,)``) [rad].

    ``pin_dx, pin_dy`` (``batch + (z_p,)`` or broadcastable) move the pin centres in
    the crank frame and ``pin_radius_delta`` changes their radii [mm]; ``disc_dx,
    disc_dy`` move the disc centre O_c in the crank frame [mm].  These hooks carry
    the manufacturing and assembly errors of SPEC section 5 without linearisation;
    ``tooth_rotation`` (``batch + (z_c,)``, tooth k = column k - 1, or ``batch + (1,)`` / a scalar for every
    tooth alike) turns each tooth of the disc clockwise about O_c by its own angle, its tooth pitch error [rad]:
    each pin is then measured against the two teeth around its tooth space, each turned by its own angle
    (:func:`_fold_to_teeth`, docs/model.md section 6.2).  ``tooth_equidistant`` [mm] and ``tooth_flank_rotation``
    [rad] (the same shapes) add to the equidistant and to the per-flank rotation of the modification of each tooth:
    per-tooth size and rotation errors, every tooth closed on its own (:func:`tooth_profiles`).  See
    :func:`topomod.model.deviations.exact_arguments`.
    ``refine_closing`` solves every pin's own closing angle beta_i (gap_i(beta_i) = 0); without it only the pins
    that set the free angle have one (beta_i = theta) and the others are NaN (the Monte Carlo path needs only
    theta and the clearances).

    Steps: the closed profile (:func:`close_profile`), the pins in the crank frame
    (:func:`_place_pins`), the gaps before take-up, the take-up of each flank
    (:func:`_take_up`) and each pin's closing angle (:func:`_closing_angles`).
    """
    mod, per_tooth = tooth_modification(gear, mod, tooth_equidistant, tooth_flank_rotation)
    prof = close_profile(gear, mod)
    pins = _place_pins(gear, mod, phase, pin_dx=pin_dx, pin_dy=pin_dy, pin_radius_delta=pin_radius_delta,
                       disc_dx=disc_dx, disc_dy=disc_dy, tooth_rotation=tooth_rotation)
    size, zp = pins.phi.shape
    if prof.radius.size != size:
        prof = _expand(prof, size)
    teeth = None
    if pins.tooth is not None or per_tooth is not None:
        rotation = pins.tooth if pins.tooth is not None else np.zeros((size, gear.teeth))
        teeth = Teeth(rotation=rotation, profiles=None if per_tooth is None else tooth_profiles(
            gear, mod, pins.batch, *(flatten(v, pins.batch, (gear.teeth,)) for v in per_tooth)))

    def gaps(theta_pin, guess):
        """Gap of every pin ``(n, z_p)`` with the disc turned by ``theta_pin`` in each pin's closing sense."""
        x, y = _disc_frame(pins.cx, pins.cy, pins.base_angle + pins.sense * theta_pin)
        return pin_gaps(prof, x, y, pins.r_pin, guess, teeth)

    gap0, guess = gaps(np.zeros((size, zp)), None)
    # A flank whose pins still overlap the disc after turning it back by a quarter of a tooth pitch is
    # jammed: no rotation frees it (the tooth space is narrower than the pin); its free angle is -inf.
    theta, clear, converged, guess = _take_up(gaps, pins, gap0, guess, jam_limit=jam_limit(gear), tol=tol,
                                              max_iter=max_iter)
    on = pins.flank != 0
    if refine_closing:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            beta = np.where(on, _per_pin(theta, pins.flank) + clear / pins.lever, np.nan)
        beta = _closing_angles(gaps, pins, theta, clear, beta, guess, tol=tol)
    else:  # not computed: only the pins that set the free angle are known (beta_i = theta)
        beta = np.where(on & (np.abs(clear) < tol), _per_pin(theta, pins.flank), np.nan)
    return clearance_result(pins, gap0, clear, beta, theta, converged, max_iter=max_iter)


def jam_limit(gear: Gear) -> float:
    """A flank still overlapping after the disc is turned back past this is jammed: -pi/(2 z_c) [rad]."""
    return -0.5 * np.pi / gear.teeth


def clearance_result(pins: _Pins, gap0, clear, beta, theta, converged, *, max_iter: int) -> Clearance:
    """The :class:`Clearance` of the exact path from the per-pin results ``(n, z_p)`` of either engine
    (NaN for pins of neither flank), with the ConvergenceWarning of samples whose take-up did not converge."""
    if not converged.all():
        warnings.warn(f"exact take-up did not converge in {max_iter} iterations for "
                      f"{int((~converged).sum())} of {converged.size} samples", ConvergenceWarning, stacklevel=3)
    on = pins.flank != 0
    gap0 = np.where(on, gap0, np.nan)
    clear = np.where(on, clear, np.nan)
    batch, shape = pins.batch, pins.batch + (pins.phi.shape[-1],)
    return Clearance(phi=pins.phi.reshape(shape), arm=pins.arm.reshape(shape), flank=pins.flank.reshape(shape),
                     gap=gap0.reshape(shape), closing_angle=beta.reshape(shape),
                     free_angle=theta.reshape(batch + (2,)), clearance=clear.reshape(shape),
                     converged=converged.reshape(batch), model="exact")


@dataclass(frozen=True)
class _Pins:
    """The pins of a flattened batch in the crank frame; per-pin arrays ``(n, z_p)``, n samples."""

    batch: tuple
    """Batch shape ``()`` or ``(S,)`` of the call (n = its size)."""
    phi: np.ndarray
    """Mesh angles phi_i [rad]."""
    cx: np.ndarray
    """Pin centre x in the crank frame, moved by the pin and disc errors [mm]."""
    cy: np.ndarray
    """Pin centre y [mm]."""
    r_pin: np.ndarray
    """Pin radius with its error [mm]."""
    flank: np.ndarray
    """+1 right, -1 left, 0 root/tip [-]."""
    arm: np.ndarray
    """Signed force arm l_i [mm] (:func:`topomod.model.mesh.force_arm`)."""
    lever: np.ndarray
    """|l_i| [mm]."""
    sense: np.ndarray
    """Closing sense of each pin: +1 clockwise, -1 counter-clockwise, 0 none [-]."""
    base_angle: np.ndarray
    """Disc rotation before take-up, i_H*psi plus a rotation common to all teeth [rad]."""
    tooth: np.ndarray | None
    """Rotation of every tooth ``(n, z_c)`` where ``tooth_rotation`` has a column per tooth, else None (a rotation
    common to all teeth is in ``base_angle``) [rad]."""


def _place_pins(gear: Gear, mod: Modification, phase, *, pin_dx, pin_dy, pin_radius_delta, disc_dx, disc_dy,
                tooth_rotation) -> _Pins:
    """Broadcast the call to one flat batch of n samples and place the pins in the crank frame."""
    phase = np.asarray(phase, float)
    per_pin_batch = lambda v: np.shape(v)[:-1] if np.ndim(v) > 1 else ()
    batch = np.broadcast_shapes(batch_shape(gear, mod), phase.shape, per_pin_batch(pin_dx), per_pin_batch(pin_dy),
                                per_pin_batch(pin_radius_delta), per_pin_batch(tooth_rotation),
                                np.shape(disc_dx), np.shape(disc_dy))
    zp, zc = gear.pins, gear.teeth
    common, tooth = split_teeth(tooth_rotation, "tooth_rotation", zc)  # every tooth alike: the disc turned
    common = flatten(common, batch)[:, None]
    if tooth is not None:
        tooth = flatten(tooth, batch, (zc,))
    to2 = lambda v: flatten(v, batch, (zp,))
    to1 = lambda v: flatten(v, batch)[:, None]
    psi = to1(phase)
    phi = mesh.mesh_angles(zp, psi[:, 0])
    rp, a = to1(gear.pin_circle_radius), to1(gear.eccentricity)
    flank = mesh.flank_of(phi)
    arm = mesh.force_arm(gear, phi)
    return _Pins(batch=batch, phi=phi, cx=rp * np.sin(phi) + to2(pin_dx) - to1(disc_dx),
                 cy=rp * np.cos(phi) - a + to2(pin_dy) - to1(disc_dy),
                 r_pin=to1(gear.pin_radius) + to2(pin_radius_delta), flank=flank, arm=arm, lever=np.abs(arm),
                 sense=flank.astype(float), base_angle=gear.ratio * psi + common, tooth=tooth)


def split_teeth(value, name: str, teeth: int):
    """A per-tooth argument ``batch + (z_c,)`` as (the part common to all teeth ``batch``, the per-tooth array or
    None): ``batch + (1,)`` or a scalar is common; a trailing axis of z_c columns is per tooth (its common part 0)."""
    value = np.asarray(value, float)
    if value.ndim and value.shape[-1] not in (1, teeth):
        raise ModelInputError(f"{name} has {value.shape[-1]} columns; expected {teeth} (one per tooth) or 1")
    if value.ndim and value.shape[-1] == teeth:
        return np.zeros(value.shape[:-1]), value
    return (value[..., 0] if value.ndim else value), None


def tooth_modification(gear: Gear, mod: Modification, equidistant, rotation):
    """The modification with the parts of the per-tooth ``equidistant`` and ``rotation`` common to all teeth added,
    and the per-tooth parts ``(equidistant, rotation)`` (each ``batch + (z_c,)``, zeros where one has none), or None
    if every tooth has the same profile."""
    (eq_common, eq_teeth), (rot_common, rot_teeth) = (split_teeth(v, name, gear.teeth) for v, name in (
        (equidistant, "tooth_equidistant"), (rotation, "tooth_flank_rotation")))
    if np.ndim(eq_common) or np.ndim(rot_common) or eq_common != 0.0 or rot_common != 0.0:
        mod = dataclasses.replace(mod, equidistant=mod.equidistant + eq_common, rotation=mod.rotation + rot_common)
    if eq_teeth is None and rot_teeth is None:
        return mod, None
    zeros = lambda v, other: np.zeros(other.shape) if v is None else v
    eq_teeth, rot_teeth = zeros(eq_teeth, rot_teeth), zeros(rot_teeth, eq_teeth)
    try:  # every tooth's modification within the ranges of Modification
        Modification(equidistant=np.ravel(np.expand_dims(mod.equidistant, -1) + eq_teeth),
                     rotation=np.ravel(np.expand_dims(mod.rotation, -1) + rot_teeth))
    except ModelInputError as exc:
        raise ModelInputError(f"a tooth's modification (tooth_equidistant, tooth_flank_rotation added): "
                              f"{exc}") from None
    return mod, (eq_teeth, rot_teeth)


def _per_pin(theta, flank):
    """The free angle ``(n, 2)`` of each pin's flank, ``(n, z_p)``; 0 for pins of neither flank."""
    return np.where(flank > 0, theta[:, :1], np.where(flank < 0, theta[:, 1:], 0.0))


def _take_up(gaps, pins: _Pins, gap0, guess, *, jam_limit: float, tol: float, max_iter: int):
    """Free angle of each sense by Newton on theta with secant slopes per pin, until a flank's smallest
    clearance is below ``tol``.

    ``gaps(theta_pin, guess)`` gives the gaps ``(n, z_p)`` at per-pin rotations.  A flank still
    overlapping after turning back past ``jam_limit`` [rad] is jammed (theta = -inf; its clearances are those at
    ``jam_limit``).  Returns the free angles ``(n, 2)`` [rad], the clearances at each sample's settled take-up
    ``(n, z_p)`` [mm], the per-sample convergence flag ``(n,)`` and the last nearest-point parameters (warm start).
    """
    flank, lever = pins.flank, pins.lever
    size, zp = gap0.shape
    on = flank != 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        beta = np.where(on, gap0 / lever, np.nan)
    theta = flank_minimum(beta, flank)
    settled = np.zeros((size, 2), bool)
    final = np.full((size, zp), np.nan)  # each sample's clearances when its flanks settle
    prev_at, prev_gap = np.zeros((size, zp)), gap0  # the last evaluation, for secant slopes per pin
    for _ in range(max_iter):
        at = _per_pin(np.where(np.isfinite(theta), theta, 0.0), flank)
        clear, guess = gaps(at, guess)
        worst = flank_minimum(clear, flank)
        settled_now = settled | (np.abs(worst) < tol)
        jammed = ~settled_now & (worst < 0) & (theta < jam_limit)
        theta = np.where(jammed, -np.inf, theta)
        fresh = (settled_now | jammed) & ~settled
        pin_fresh = np.where(flank > 0, fresh[:, :1], np.where(flank < 0, fresh[:, 1:], False))
        final = np.where(pin_fresh, clear, final)
        settled = settled_now | jammed
        if settled.all():
            break
        # secant slope of each pin's gap in the rotation; the nominal arm where there is no secant yet
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            slope = (prev_gap - clear) / (at - prev_at)
            slope = np.where((slope > 0.1 * lever) & (slope < 10.0 * lever), slope, lever)
            step = np.where(on, clear / slope, np.inf)
        prev_at, prev_gap = at, clear
        theta = np.where(settled, theta, theta + flank_minimum(step, flank))
    converged = settled.all(axis=-1)
    clear = np.where(np.isnan(final), clear, final)
    jammed = np.isneginf(theta)
    if jammed.any():  # a jammed flank's clearances are those at the jam limit, not at the iterate that passed it
        at = _per_pin(np.where(jammed, jam_limit, np.where(np.isfinite(theta), theta, 0.0)), flank)
        at_limit, guess = gaps(at, guess)
        clear = np.where(_per_pin(jammed.astype(float), flank) > 0, at_limit, clear)
    return theta, clear, converged, guess


def _closing_angles(gaps, pins: _Pins, theta, clear, beta, guess, *, tol: float):
    """Each pin's own closing angle beta_i, gap_i(beta_i) = 0, by the secant method, ``(n, z_p)`` [rad].

    Starts from the first-order estimate ``beta`` = theta + Delta_i/|l_i| (theta and the clearances
    ``clear`` from :func:`_take_up`); NaN for pins of neither flank, of a jammed flank, or still
    further than 1e3*tol from closing after CLOSING_ITERATIONS steps.
    """
    flank, lever = pins.flank, pins.lever
    on = flank != 0
    b0, g_prev = _per_pin(np.where(np.isfinite(theta), theta, 0.0), flank), clear
    beta = np.where(on & np.isfinite(beta), beta, 0.0)
    for _ in range(CLOSING_ITERATIONS):
        g_beta, _ = gaps(beta, guess)
        done = ~on | (np.abs(g_beta) < tol)
        if done.all():
            break
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            slope = (g_prev - g_beta) / (beta - b0)
            slope = np.where(np.isfinite(slope) & (slope > 0), slope, lever)
            b0, g_prev = beta, g_beta
            beta = np.where(done, beta, beta + g_beta / slope)
    return np.where(on & np.isfinite(_per_pin(theta, flank)) & (np.abs(g_beta) < 1e3 * tol), beta, np.nan)


def _expand(prof: ClosedProfile, size: int) -> ClosedProfile:
    """Repeat a one-sample profile over ``size`` samples (phase or pin errors batched, design not)."""
    rep = lambda v: np.repeat(v, size, axis=0) if isinstance(v, np.ndarray) else v
    return ClosedProfile(**{k: rep(getattr(prof, k)) for k in prof.__dataclass_fields__})
