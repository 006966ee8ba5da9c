"""Compiled kernel of the exact clearance (numba): :func:`topomod.model.exact.exact_clearance`, per sample.

The same geometry and the same steps as the numpy implementation in :mod:`topomod.model.exact` (which stays
the reference of the tests), one sample at a time instead of one batch at a time: the closed right flank of
tooth 1 (:func:`topomod.model.trace_kernel._close`, the transcription of ``exact.close_profile`` that the
profile-trace kernel uses), then for every pin of each flank the gap before take-up, the take-up of the flank
(:func:`_take_up`: Newton on the free angle with each pin's exact closing rate, over candidate pins between full
passes; a flank that interferes before take-up follows the reference's secant steps, :func:`_take_up_secant`; the
jammed-flank rule) and, if asked, each pin's own closing angle by the secant method.  Every gap is the folded
point-to-profile distance of ``exact.pin_gaps``: the nearest point on each smooth piece by the bracketed Newton of
``exact._nearest_on_pieces``, then the closing segments; with tooth pitch errors, the distance to the nearer of the
two teeth around the pin's tooth space, each turned by its own error (``exact._fold_to_teeth``; the farther tooth
is skipped where a lower bound shows it cannot be nearer, :func:`_gap`).

The pins are placed in numpy by ``exact._place_pins`` and the generating motion and relief coefficients by
``exact._generating_motion`` and ``exact._relief_pieces`` (one definition of each); the kernel gets plain
arrays and returns the per-pin gaps, clearances and closing angles, the free angles and the flags, which
``exact.clearance_result`` turns into the :class:`~topomod.model.takeup.Clearance` of the numpy path.

Differences from the numpy code (docs/model.md section 6.5).  The take-up's iteration (above): it stops at the same
tolerance on the flank's smallest clearance, but at another point of that band, so the free angles agree to the
band's width over the deciding pin's closing rate, not to rounding, and under an iteration cap the two stop at
different iterates.  The rest at the level of rounding: the pin centre
turned with the disc and folded into the wedge is computed from its polar angle (one sine and cosine per
evaluation instead of a rotation, an ``arctan2`` and a ``hypot``); the piece points use the angle-difference
identity of ``trace_kernel._curve``; each piece's Newton starts from the pin's mesh angle the first time and
then from its last nearest point moved to first order in the pin's folded angle (numpy: mid-piece, then the
last point); the distance is that of the last point evaluated (numpy evaluates once more after the last step
below PARAM_TOL); the nearest point's Newton ends on the minimum of its quadratic model once the step is below
ACCEPT_STEP.  Tolerances and iteration caps are those of the numpy code (tests/model/test_exact_kernel.py).
Each sample is computed on its own, so the result depends neither on the batch nor on the number of threads; as
in :mod:`topomod.model.load_kernel`, batches of PARALLEL_MIN samples or more called from the main thread run the
parallel loop, the others the serial one.
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np
from numba.extending import overload

from .batch import batch_shape, flatten
from .exact import (CLOSING_ITERATIONS, PARAM_TOL, TAKE_UP_ITERATIONS, TAKE_UP_TOL, _generating_motion,
                    _place_pins, _relief_pieces, clearance_result, jam_limit, refuse_rotation, tooth_modification)
from .takeup import Clearance
from .trace_kernel import _close

__all__ = ["exact_clearance"]

#: Samples per block of the parallel loop: each block allocates its scratch arrays once.
BLOCK = 64

#: Smallest batch given to the parallel loop (below it there are at most two blocks to share).
PARALLEL_MIN = 2 * BLOCK

#: Pins whose first-order closing angle is within this of the smallest are the take-up's candidates [rad].
CANDIDATE_ANGLE = 1e-5

#: A Newton step of the nearest-point parameter below this ends its iteration without another evaluation: the
#: squared distance is the minimum d^2 - g^2/h of the local quadratic model, off by the cubic term of d^2 in the
#: step.  Measured against the numpy reference (which evaluates after a step below PARAM_TOL) on the random designs
#: of tests/model/test_exact_kernel.py: gaps 1e-11 mm apart at 1e-4, 1e-8 mm at 1e-3 (the cube of the step), so
#: at 5e-5 about 1e-12 mm; it saves one of the two or three curve evaluations of most nearest points [rad].
ACCEPT_STEP = 5e-5

#: A far tooth is skipped while its margin over the near one exceeds the turn's bound by this [mm]: the nearest
#: points are resolved to ~1e-12 mm, so the comparison cannot flip on their error.
MARGIN_SLACK = 1e-9

#: Iteration cap of the nearest-point Newton on one piece (``max_iter`` of exact._nearest_on_pieces).
NEAREST_ITERATIONS = 40


@numba.njit(cache=True, error_model="numpy")
def _curve2(t, radius, ecc, k1, ratio, offset, d_offset, dd_offset, rotation):
    """Point and first two derivatives in t of the profile family (model.profile.curve, derivatives=2)."""
    cos_t, sin_t = math.cos(t), math.sin(t)
    q = 1.0 / math.sqrt(1.0 + k1 * k1 - 2.0 * k1 * cos_t)
    w = offset * q
    theta = ratio * t + rotation
    big_a = radius - w
    big_b = ecc - k1 * w
    st, ct = math.sin(theta), math.cos(theta)
    sa, ca = sin_t * ct - cos_t * st, cos_t * ct + sin_t * st  # alpha = t - theta (trace_kernel._curve)
    p = 1.0 - ratio
    ds = 2.0 * k1 * sin_t
    q3 = q * q * q
    dq = -0.5 * q3 * ds
    dw = d_offset * q + offset * dq
    da, db = -dw, -k1 * dw
    x = big_a * sa + big_b * st
    y = big_a * ca - big_b * ct
    dx = da * sa + big_a * p * ca + db * st + big_b * ratio * ct
    dy = da * ca - big_a * p * sa - db * ct + big_b * ratio * st
    dds = 2.0 * k1 * cos_t
    ddq = 0.75 * q3 * q * q * ds * ds - 0.5 * q3 * dds
    ddw = dd_offset * q + 2.0 * d_offset * dq + offset * ddq
    dda, ddb = -ddw, -k1 * ddw
    ddx = (dda * sa + 2.0 * da * p * ca - big_a * p * p * sa
           + ddb * st + 2.0 * db * ratio * ct - big_b * ratio * ratio * st)
    ddy = (dda * ca - 2.0 * da * p * sa - big_a * p * p * ca
           - ddb * ct + 2.0 * db * ratio * st + big_b * ratio * ratio * ct)
    return x, y, dx, dy, ddx, ddy


@numba.njit(cache=True, error_model="numpy")
def _piece2(phi, motion, kappa, c0, big1, big2):
    """Right-flank point of one relief piece with two derivatives (model.exact._piece_point, derivatives=2)."""
    radius, ecc, k1, ratio, rotation, base = motion
    if big1 == 0.0 and big2 == 0.0:  # the working segment: no exponentials
        return _curve2(phi, radius, ecc, k1, ratio, base + c0, 0.0, 0.0, rotation)
    up = math.exp(kappa * (phi - math.pi))
    down = math.exp(-kappa * phi)
    offset = base + c0 + big1 * up + big2 * down
    d1 = kappa * (big1 * up - big2 * down)
    d2 = kappa * kappa * (big1 * up + big2 * down)
    return _curve2(phi, radius, ecc, k1, ratio, offset, d1, d2, rotation)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _nearest_on_piece(qx, qy, k, j, guess, motion, kappa, coef, lo, hi, ends):
    """Squared distance from (qx, qy) to piece j of closed flank k and the parameter of its nearest point
    (exact._nearest_on_pieces): the nearer end, or an interior minimum by Newton in a shrinking bracket with a
    regula falsi fallback.  (The geometry arrays are indexed in place, not sliced: a view per call costs.)"""
    ex0, ey0, tx0, ty0 = ends[k, j, 0, 0], ends[k, j, 0, 1], ends[k, j, 0, 2], ends[k, j, 0, 3]
    ex1, ey1, tx1, ty1 = ends[k, j, 1, 0], ends[k, j, 1, 1], ends[k, j, 1, 2], ends[k, j, 1, 3]
    da = 2.0 * ((ex0 - qx) * tx0 + (ey0 - qy) * ty0)
    db = 2.0 * ((ex1 - qx) * tx1 + (ey1 - qy) * ty1)
    d2a = (ex0 - qx) ** 2 + (ey0 - qy) ** 2
    d2b = (ex1 - qx) ** 2 + (ey1 - qy) ** 2
    best, arg = (d2b, hi[k, j]) if d2b < d2a else (d2a, lo[k, j])
    end = 1 if d2b < d2a else 0
    bx, by = ends[k, j, end, 0], ends[k, j, end, 1]
    if not (da < 0.0 and db > 0.0):
        return best, arg, 0.0, bx, by
    a, b = lo[k, j], hi[k, j]
    ga, gb = 0.5 * da, 0.5 * db  # g = (P - C).P' at the bracket ends: ga < 0 < gb
    x = guess if a < guess < b else 0.5 * (a + b)
    c0, big1, big2 = coef[j, 0], coef[j, 1], coef[j, 2]
    d2, rate, px, py = math.inf, 0.0, 0.0, 0.0
    for _ in range(NEAREST_ITERATIONS):
        px, py, dpx, dpy, ddpx, ddpy = _piece2(x, motion, kappa, c0, big1, big2)
        rx, ry = px - qx, py - qy
        d2 = rx * rx + ry * ry
        g = rx * dpx + ry * dpy
        h = dpx * dpx + dpy * dpy + rx * ddpx + ry * ddpy
        rate = (dpx * qy - dpy * qx) / h  # dt/df at the minimum: h dt = P'.dQ, dQ/df = (qy, -qx)
        if g < 0.0:
            a, ga = x, g
        if g > 0.0:
            b, gb = x, g
        newton = x - g / h
        falsi = a - ga * (b - a) / (gb - ga)
        width = b - a
        if not math.isfinite(falsi):
            falsi = 0.5 * (a + b)
        falsi = min(max(falsi, a + 0.05 * width), b - 0.05 * width)
        inside = h > 0.0 and a < newton < b
        if inside and abs(newton - x) < ACCEPT_STEP:  # the minimum of the local quadratic model: see ACCEPT_STEP
            step, model = newton - x, d2 - g * g / h
            if model < best:
                return model, newton, rate, px + step * dpx, py + step * dpy
            return best, arg, 0.0, bx, by
        new = newton if inside else falsi
        stop = (inside and abs(new - x) < PARAM_TOL) or width < PARAM_TOL or g == 0.0
        x = new
        if stop:
            break
    # the distance at the last point evaluated (the numpy code evaluates the curve once more, at the step just
    # taken): after a step below PARAM_TOL it exceeds the minimum by ~|P'|^2 step^2 / 2, below 1e-12 mm^2
    if d2 < best:
        return d2, x, rate, px, py
    return best, arg, 0.0, bx, by


@numba.njit(cache=True, error_model="numpy", inline="always")
def _segment_d2(px, py, segs, k, kk):
    """Squared distance from (px, py) to closing segment kk of closed flank k (exact._segment_d2) and its nearest
    point."""
    ax, ay, bx, by = segs[k, kk, 0], segs[k, kk, 1], segs[k, kk, 2], segs[k, kk, 3]
    ex, ey = bx - ax, by - ay
    ll = ex * ex + ey * ey
    s = ((px - ax) * ex + (py - ay) * ey) / ll if ll > 0.0 else 0.0
    s = min(max(s, 0.0), 1.0)
    nx, ny = ax + s * ex, ay + s * ey
    dx, dy = nx - px, ny - py
    return dx * dx + dy * dy, nx, ny


@numba.njit(cache=True, error_model="numpy", inline="always")
def _distance(radius, folded, guess, first, k, table, kappa, coef, lo, hi, ends, segs, seg_ok):
    """Squared distance from the point at ``radius`` and clockwise angle ``folded`` (in the wedge of the right flank
    of tooth 1, or near it) to the closed flank ``k`` of the geometry arrays (pieces, then segments), the point
    (qx, qy) and its nearest point (nx, ny).  ``guess[first:first + 3]`` is the warm start of each piece, updated:
    the parameter of its last nearest point, its rate dt/df in the folded angle f, and that f."""
    motion = (table[k, 0], table[k, 1], table[k, 2], table[k, 3], table[k, 4], table[k, 5])
    qx, qy = radius * math.sin(folded), radius * math.cos(folded)
    best, nx, ny = math.inf, qx, qy
    for j in range(3):
        if not hi[k, j] > lo[k, j]:
            continue
        r = first + j
        start = guess[r, 0] + guess[r, 1] * (folded - guess[r, 2])  # the last minimum moved to first order
        d2, arg, rate, px, py = _nearest_on_piece(qx, qy, k, j, start, motion, kappa, coef, lo, hi, ends)
        guess[r, 0], guess[r, 1], guess[r, 2] = arg, rate, folded
        if d2 < best:
            best, nx, ny = d2, px, py
    for kk in range(4):
        if seg_ok[k, kk]:
            d2, px, py = _segment_d2(qx, qy, segs, k, kk)
            if d2 < best:
                best, nx, ny = d2, px, py
    return best, qx, qy, nx, ny


@numba.njit(cache=True, error_model="numpy", inline="always")
def _gap_rate(best, qx, qy, nx, ny, df, pin_radius):
    """The gap [mm] from the squared distance ``best`` of the point (qx, qy) to its nearest point (nx, ny), and its
    derivative in the disc's turn [mm/rad]: the unit normal dotted with the point's velocity, dq/df = (qy, -qx)
    times ``df`` = d folded / d turn (the distance to a fixed set changes at that rate where its nearest point is
    unique)."""
    distance = math.sqrt(best)
    rate = ((qx - nx) * qy - (qy - ny) * qx) * df / distance if distance > 0.0 else 0.0
    return distance - pin_radius, rate


@numba.njit(cache=True, error_model="numpy", inline="always")
def _gap_folded(radius, polar, turn, pin_radius, guess, geo):
    """:func:`_gap` of a disc of identical teeth: the pin folded into the wedge (exact._fold) of the one closed
    flank (``geo`` of 9 items)."""
    table, kappa, coef, w, lo, hi, ends, segs, seg_ok = geo
    b = (polar - turn) % (2.0 * w)  # the disc turned clockwise by ``turn`` sees the pin turned back by it
    folded, df = (b - 2.0 * w, -1.0) if b > w else (-b, 1.0)  # df: d folded / d turn
    best, qx, qy, nx, ny = _distance(radius, folded, guess, 0, 0, table, kappa, coef, lo, hi, ends, segs, seg_ok)
    return _gap_rate(best, qx, qy, nx, ny, df, pin_radius)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _gap_teeth(radius, polar, turn, pin_radius, guess, geo):
    """:func:`_gap` of a disc whose teeth differ (``geo`` of 10 items, the last the rotation of every tooth (z_c,)
    [rad]; one closed flank per tooth, or one for all): the pin against each of the two teeth around its tooth
    space (exact._fold_to_teeth), the nearer first; the farther one only where it could be nearer: a tooth folded
    onto tooth 1 lies at clockwise angles in [-w, 0], so a point at angle f > 0 is at least radius*sin(f) from it.
    ``guess`` rows 0-2 for the nearer tooth, 3-5 for the other, 6 the far tooth's margin."""
    table, kappa, coef, w, lo, hi, ends, segs, seg_ok, tooth = geo
    angle = polar - turn
    m = round(angle / (2.0 * w))  # the nearest root axis (exact.neighbour_teeth)
    u = angle - 2.0 * w * m
    near = int(-m) % tooth.size  # the tooth on the counter-clockwise side, then the one on the clockwise side
    far = (near - 1) % tooth.size
    s_near, s_far = u - tooth[near] + w, u - tooth[far] - w
    if abs(s_far) < abs(s_near):  # the pin is on the clockwise tooth's side
        near, far, s_near, s_far = far, near, s_far, s_near
    f_near, f_far = abs(s_near) - w, abs(s_far) - w
    df_near, df_far = (-1.0 if s_near > 0.0 else 1.0), (-1.0 if s_far > 0.0 else 1.0)
    k_near, k_far = (near, far) if lo.shape[0] > 1 else (0, 0)  # per-tooth closed flanks, or one for all
    # the far tooth is also skipped where an earlier evaluation of the same two teeth found it farther by a margin
    # that the turn since cannot have used up: each distance moves by at most radius*|turn - then| (the pin centre
    # moves on a circle; a distance to a fixed set is 1-Lipschitz), so the margin shrinks by at most twice that
    pair = float(near * 4096 + far)
    memo = guess[6]  # (margin [mm], turn then [rad], pair)
    kept = memo[2] == pair and memo[0] > 2.0 * radius * abs(turn - memo[1]) + MARGIN_SLACK
    best, qx, qy, nx, ny, df, d_near = math.inf, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for c in range(2):  # one call site of _distance: it is inlined, and so is the Newton it holds
        if c == 1:
            d_near = math.sqrt(best)
            if kept:
                break
            if f_far > 0.0 and f_far < 0.5 * math.pi and radius * math.sin(f_far) >= d_near:
                memo[0], memo[1], memo[2] = radius * math.sin(f_far) - d_near, turn, pair  # a lower bound
                break  # the far tooth cannot be nearer
        f, k = (f_near, k_near) if c == 0 else (f_far, k_far)
        d2, px, py, mx, my = _distance(radius, f, guess, 3 * c, k, table, kappa, coef, lo, hi, ends, segs, seg_ok)
        if c == 1:
            memo[0], memo[1], memo[2] = math.sqrt(d2) - d_near, turn, pair
        if d2 < best:
            best, qx, qy, nx, ny, df = d2, px, py, mx, my, (df_near if c == 0 else df_far)
    return _gap_rate(best, qx, qy, nx, ny, df, pin_radius)


def _gap(radius, polar, turn, pin_radius, guess, geo):
    """Gap of a pin at distance ``radius`` from O_c and clockwise polar angle ``polar`` in the crank frame, with the
    disc turned clockwise by ``turn`` [mm], and its derivative in ``turn`` [mm/rad]: :func:`_gap_folded` or
    :func:`_gap_teeth` by the layout of ``geo``, chosen when numba compiles the caller (:func:`_gap_overload`)."""
    raise NotImplementedError("compiled only")


@overload(_gap, inline="always")
def _gap_overload(radius, polar, turn, pin_radius, guess, geo):
    """Compile-time choice of the gap of :func:`_gap`: each layout of ``geo`` gets its own compiled take-up, so the
    identical-teeth path carries no branch and no code of the other (a runtime branch cost it ~30 %)."""
    return (_gap_folded if len(geo) == 9 else _gap_teeth).py_func


@numba.njit(cache=True, error_model="numpy", inline="always")
def _flank_min(values, flank, sense):
    """Minimum of ``values`` over the pins of a flank, inf if it has none, NaN if one is NaN (np.min)."""
    out = math.inf
    for i in range(values.size):
        if flank[i] == sense:
            out = _min_nan(out, values[i])
    return out


@numba.njit(cache=True, error_model="numpy")
def _evaluate(geo, pins, guess, turns, active, out, closing):
    """Gaps of the pins with ``active[i]`` at disc rotations ``turns[i]`` in each pin's closing sense, into ``out[i]``
    [mm], and the rate at which each closes, -d gap/d turns[i], into ``closing[i]`` [mm/rad] (the one place that
    calls :func:`_gap`, which is inlined here)."""
    radius, polar, r_pin, flank, lever, base, phi = pins
    for i in range(flank.size):
        if active[i]:
            out[i], rate = _gap(radius[i], polar[i], base[i] + flank[i] * turns[i], r_pin[i], guess[i], geo)
            closing[i] = -flank[i] * rate


@numba.njit(cache=True, error_model="numpy", inline="always")
def _closing_rate(rate, lever):
    """The rate at which a pin's gap closes in the rotation, -d gap/d turn, where it is within a factor 10 of the
    pin's arm |l_i| (the rate of the unmodified mesh); the arm otherwise (a pin whose nearest point jumps) [mm/rad]."""
    return rate if rate > 0.1 * lever and rate < 10.0 * lever else lever


@numba.njit(cache=True, error_model="numpy")
def _take_up(sense, geo, pins, tol, max_iter, jam, guess, step, turns, active, rates, wanted, clear):
    """Free angle of the flank of ``sense`` and whether it settled; ``clear`` gets the clearances of its pins there.

    Newton on the smallest clearance of the flank (exact._take_up): the rotation advances by the smallest of the
    pins' steps clearance/closing rate, ``step`` holding them from the gaps before take-up on entry.  A pass over
    every pin of the flank sets the candidates, the pins whose step is within CANDIDATE_ANGLE of the smallest; the
    passes after it evaluate those only, until one of them would decide (the flank settles within ``tol``, jams, or
    the iteration cap is reached): then the other pins are evaluated at the same rotation and the decision is
    taken on all of them, or the iteration goes on from that full pass.  So every outcome rests on every pin at
    one rotation, as in the numpy reference.  The candidate passes also end, with a full pass, once the rotation
    has gone past the first-order closing angle of a pin left out (``reach``): a candidate that hardly closes
    (a tip pin, its rate near zero) would otherwise carry the rotation far past the pins that close first.
    Jammed (free angle -inf): a clearance still negative after the disc is turned back past ``jam``."""
    flank = pins[3]
    th = _flank_min(step, flank, sense)
    reach = _candidates(step, flank, sense, th, 0.0, wanted)
    full = False  # whether the next pass covers every pin of the flank
    for it in range(max_iter):
        at = th if math.isfinite(th) else 0.0
        for i in range(flank.size):
            active[i] = flank[i] == sense and (full or wanted[i])
            turns[i] = at
        _evaluate(geo, pins, guess, turns, active, clear, rates)
        worst = _masked_min(clear, active)
        deciding = abs(worst) < tol or (worst < 0.0 and th < jam) or it == max_iter - 1
        if deciding and not full:  # confirm on the pins left out, at the same rotation
            for i in range(flank.size):
                active[i] = flank[i] == sense and not wanted[i]
            _evaluate(geo, pins, guess, turns, active, clear, rates)
            worst = _min_nan(worst, _masked_min(clear, active))
            full = True
            for i in range(flank.size):
                active[i] = flank[i] == sense
        if abs(worst) < tol:
            return th, True
        if worst < 0.0 and th < jam:  # jammed: no rotation frees the flank
            return _jammed(sense, geo, pins, jam, guess, turns, active, rates, clear), True
        smallest = math.inf
        for i in range(flank.size):
            if active[i]:
                step[i] = clear[i] / _closing_rate(rates[i], pins[4][i])
                smallest = _min_nan(smallest, step[i])
        if full:
            reach = _candidates(step, flank, sense, smallest, th, wanted)
        th = th + smallest
        full = not th <= reach  # past a left-out pin's closing angle (or NaN): the next pass covers every pin
    return th, False


@numba.njit(cache=True, error_model="numpy", inline="always")
def _candidates(step, flank, sense, smallest, at, wanted):
    """Mark in ``wanted`` the pins of the flank whose step (from the rotation ``at``) is within CANDIDATE_ANGLE of
    the ``smallest``; return the rotation at which the first pin left out closes to first order (inf if none)."""
    left_out = math.inf
    for i in range(flank.size):
        wanted[i] = flank[i] == sense and step[i] <= smallest + CANDIDATE_ANGLE
        if flank[i] == sense and not wanted[i]:
            left_out = _min_nan(left_out, step[i])
    return at + left_out


@numba.njit(cache=True, error_model="numpy", inline="always")
def _min_nan(a, b):
    """The smaller of a and b, NaN if either is (numba's min(a, b) drops a NaN b)."""
    return a if a < b or math.isnan(a) else b


@numba.njit(cache=True, error_model="numpy")
def _jammed(sense, geo, pins, jam, guess, turns, active, rates, clear):
    """The free angle of a jammed flank, -inf, with the clearances of its pins at the jam limit in ``clear``."""
    flank = pins[3]
    for i in range(flank.size):
        active[i] = flank[i] == sense
        turns[i] = jam
    _evaluate(geo, pins, guess, turns, active, clear, rates)
    return -math.inf


@numba.njit(cache=True, error_model="numpy")
def _take_up_secant(sense, geo, pins, tol, max_iter, jam, guess, gap0, prev_gap, step, turns, active, rates, clear):
    """:func:`_take_up` for a flank that interferes before take-up, by the steps of the numpy reference (exact._take_up):
    every pin in every pass, secant rates, the first step on the nominal arms.  Whether such a flank jams depends on
    the path of the iteration, so it follows the reference's path; these are the interfering designs, where the
    closing rates of :func:`_gap` also lose their meaning (a pin centre inside the disc)."""
    flank, lever = pins[3], pins[4]
    for i in range(flank.size):  # this flank's steps only: the other flank's, from _sample, are still to be used
        active[i] = flank[i] == sense
        if active[i]:
            step[i] = gap0[i] / lever[i]
            prev_gap[i] = gap0[i]
    th = _masked_min(step, active)
    prev_at = 0.0
    for _ in range(max_iter):
        at = th if math.isfinite(th) else 0.0
        turns[:] = at
        _evaluate(geo, pins, guess, turns, active, clear, rates)
        worst = _masked_min(clear, active)
        if abs(worst) < tol:
            return th, True
        if worst < 0.0 and th < jam:  # jammed: no rotation frees the flank
            return _jammed(sense, geo, pins, jam, guess, turns, active, rates, clear), True
        for i in range(flank.size):  # secant slope of each pin's gap in the rotation; the nominal arm without one
            if active[i]:
                step[i] = clear[i] / _closing_rate((prev_gap[i] - clear[i]) / (at - prev_at), lever[i])
                prev_gap[i] = clear[i]
        prev_at = at
        th = th + _masked_min(step, active)
    return th, False


@numba.njit(cache=True, error_model="numpy", inline="always")
def _masked_min(values, mask):
    """Minimum of ``values`` where ``mask``, inf if none, NaN if one is NaN (np.min)."""
    out = math.inf
    for i in range(values.size):
        if mask[i]:
            out = _min_nan(out, values[i])
    return out


@numba.njit(cache=True, error_model="numpy")
def _sample(s, geo, pins, tol, max_iter, jam, refine, scratch, gap0, clear, beta, theta, converged):
    """One sample into row s of the outputs; ``geo`` its closed flank, ``pins`` its pin arrays (exact_clearance)."""
    radius, polar, r_pin, flank, lever, base, phi = pins
    guess, current, prev_gap, step, turns, active, rates, wanted = scratch
    zp = flank.size
    for i in range(zp):  # first start of every piece's Newton: the pin's own contact parameter, folded onto
        # the right flank of tooth 1 (the numpy code starts mid-piece; both converge to the piece's minimum)
        m = phi[i] % (2.0 * math.pi)
        guess[i, :6, 0] = m if m <= math.pi else 2.0 * math.pi - m
        guess[i, :6, 1] = 0.0
        guess[i, :6, 2] = 0.0
        guess[i, 6, 2] = -1.0  # no margin of the far tooth yet (_gap_teeth)
        turns[i], active[i] = 0.0, flank[i] != 0
    _evaluate(geo, pins, guess, turns, active, gap0[s], rates)
    for i in range(zp):
        if flank[i] == 0:
            gap0[s, i] = math.nan
        # each pin's closing angle to first order, from its gap and the rate at which it closes
        step[i] = gap0[s, i] / _closing_rate(rates[i], lever[i]) if flank[i] != 0 else math.nan
    ok = True
    for f in range(2):  # the take-up of each flank (exact._take_up): right (sense +1), then left (-1)
        sense = 1 - 2 * f
        if _flank_min(gap0[s], flank, sense) < 0.0:  # the flank interferes before take-up
            theta[s, f], settled = _take_up_secant(sense, geo, pins, tol, max_iter, jam, guess, gap0[s], prev_gap,
                                                   step, turns, active, rates, clear[s])
        else:
            theta[s, f], settled = _take_up(sense, geo, pins, tol, max_iter, jam, guess, step, turns, active, rates,
                                            wanted, clear[s])
        ok = ok and settled
    converged[s] = ok
    for i in range(zp):
        on = flank[i] != 0
        th = theta[s, 0] if flank[i] > 0 else theta[s, 1]
        if not on:
            clear[s, i] = math.nan
        if not refine:  # only the pins that set the free angle are known (beta_i = theta)
            beta[s, i] = th if on and abs(clear[s, i]) < tol else math.nan
            continue
        # start of each pin's own closing angle by the secant method (exact._closing_angles): step = b0, prev_gap
        step[i], prev_gap[i] = (th if math.isfinite(th) else 0.0), clear[s, i]
        turns[i] = th + clear[s, i] / lever[i] if on else 0.0
        if not math.isfinite(turns[i]):
            turns[i] = 0.0
        active[i], current[i] = on, math.nan
    if not refine:
        return
    for _ in range(CLOSING_ITERATIONS):
        _evaluate(geo, pins, guess, turns, active, current, rates)
        going = False
        for i in range(zp):
            if not active[i]:
                continue
            if abs(current[i]) < tol:
                active[i] = False
                continue
            slope = (prev_gap[i] - current[i]) / (turns[i] - step[i])
            if not (math.isfinite(slope) and slope > 0.0):
                slope = lever[i]
            step[i], prev_gap[i] = turns[i], current[i]
            turns[i] = turns[i] + current[i] / slope
            going = True
        if not going:
            break
    for i in range(zp):
        th = theta[s, 0] if flank[i] > 0 else theta[s, 1]
        ok = flank[i] != 0 and math.isfinite(th) and abs(current[i]) < 1e3 * tol
        beta[s, i] = turns[i] if ok else math.nan


@numba.njit(cache=True, error_model="numpy")
def _block(start, stop, motion_table, ratio, kappa, coef, phi1, phi2, has_relief, rows, teeth, radius, polar, r_pin,
           flank, lever, base, phi, tooth, unfolded, tooth_delta, tol, max_iter, jam, refine, gap0, clear, beta, theta,
           converged, geometry_ok):
    """Samples start ... stop - 1 (see :func:`_kernel_serial`)."""
    zp = flank.shape[1]
    w = math.pi / teeth
    shapes = tooth_delta.shape[1]  # closed flanks per sample: one for all teeth, or one per tooth
    table = np.empty((shapes, 6))
    lo, hi = np.empty((shapes, 3)), np.empty((shapes, 3))
    ends, segs = np.empty((shapes, 3, 2, 4)), np.empty((shapes, 4, 4))
    seg_ok = np.empty((shapes, 4), np.bool_)
    scratch = (np.empty((zp, 7, 3)), np.empty(zp), np.empty(zp), np.empty(zp), np.empty(zp), np.empty(zp, np.bool_),
               np.empty(zp), np.empty(zp, np.bool_))
    for s in range(start, stop):
        r = rows[s]
        geometry_ok[s] = True
        for k in range(shapes):  # each closed flank with its tooth's additions to the rotation and the offset
            motion = (motion_table[r, 0], motion_table[r, 1], motion_table[r, 2], ratio,
                      motion_table[r, 3] + tooth_delta[s, k, 1], motion_table[r, 4] + tooth_delta[s, k, 0])
            for c in range(6):
                table[k, c] = motion[c]
            geometry_ok[s] = geometry_ok[s] and _close(motion, kappa[r], coef[r], phi1[r], phi2[r], has_relief, w,
                                                       lo[k], hi[k], ends[k], segs[k], seg_ok[k])
        if not geometry_ok[s]:
            continue
        pins = (radius[s], polar[s], r_pin[s], flank[s], lever[s], base[s], phi[s])
        if unfolded:  # two layouts of the geometry, two compiled take-ups (_gap_overload)
            _sample(s, (table, kappa[r], coef[r], w, lo, hi, ends, segs, seg_ok, tooth[s]), pins, tol, max_iter, jam,
                    refine, scratch, gap0, clear, beta, theta, converged)
        else:
            _sample(s, (table, kappa[r], coef[r], w, lo, hi, ends, segs, seg_ok), pins, tol, max_iter, jam, refine,
                    scratch, gap0, clear, beta, theta, converged)


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _kernel_parallel(motion_table, ratio, kappa, coef, phi1, phi2, has_relief, rows, teeth, radius, polar, r_pin,
                     flank, lever, base, phi, tooth, unfolded, tooth_delta, tol, max_iter, jam, refine, gap0, clear,
                     beta, theta, converged, geometry_ok):
    """:func:`_block` over blocks of BLOCK samples in parallel (the samples are independent)."""
    n = flank.shape[0]
    for k in numba.prange((n + BLOCK - 1) // BLOCK):
        _block(k * BLOCK, min(n, (k + 1) * BLOCK), motion_table, ratio, kappa, coef, phi1, phi2, has_relief, rows,
               teeth, radius, polar, r_pin, flank, lever, base, phi, tooth, unfolded, tooth_delta, tol, max_iter, jam,
               refine, gap0, clear, beta, theta, converged, geometry_ok)


@numba.njit(cache=True, error_model="numpy")
def _kernel_serial(motion_table, ratio, kappa, coef, phi1, phi2, has_relief, rows, teeth, radius, polar, r_pin,
                   flank, lever, base, phi, tooth, unfolded, tooth_delta, tol, max_iter, jam, refine, gap0, clear, beta,
                   theta, converged, geometry_ok):
    """All samples in this thread.  Design arrays (D rows): ``motion_table`` (D, 5) radius, eccentricity, K1',
    rotation, base offset; ``kappa``, ``phi1``, ``phi2`` (D,), ``coef`` (D, 3, 3); sample s has design ``rows[s]``.
    Pin arrays (n, z_p): distance from O_c and clockwise polar angle of the centre in the crank frame, radius,
    flank, |l_i|, disc rotation before take-up, mesh angle; ``tooth`` (n, z_c) the rotation of every tooth, read
    where ``unfolded``; ``tooth_delta`` (n, T, 2) the additions to the offset and to the rotation of every tooth's
    closed flank (T = z_c), or of the one for all (T = 1, zeros).  Outputs (n, z_p): gap0, clear, beta; (n, 2)
    theta; (n,) flags."""
    _block(0, flank.shape[0], motion_table, ratio, kappa, coef, phi1, phi2, has_relief, rows, teeth, radius, polar,
           r_pin, flank, lever, base, phi, tooth, unfolded, tooth_delta, tol, max_iter, jam, refine, gap0, clear, beta,
           theta, converged, geometry_ok)


def exact_clearance(gear, mod, phase=0.0, *, tol: float = TAKE_UP_TOL, max_iter: int = TAKE_UP_ITERATIONS,
                    refine_closing: bool = True, pin_dx=0.0, pin_dy=0.0, pin_radius_delta=0.0, disc_dx=0.0,
                    disc_dy=0.0, tooth_rotation=0.0, tooth_equidistant=0.0, tooth_flank_rotation=0.0,
                    parallel: bool | None = None) -> Clearance:
    """:func:`topomod.model.exact.exact_clearance` by the compiled kernel: the same arguments and result.

    ``parallel`` None: the parallel loop for batches of PARALLEL_MIN samples or more called from the main
    thread, else the serial one (the same bits).  Raises GeometryError as :func:`topomod.model.exact.close_profile`.
    """
    mod, per_tooth = tooth_modification(gear, mod, tooth_equidistant, tooth_flank_rotation)
    pins = _place_pins(gear, mod, phase, pin_dx=pin_dx, pin_dy=pin_dy, pin_radius_delta=pin_radius_delta,
                       disc_dx=disc_dx, disc_dy=disc_dy, tooth_rotation=tooth_rotation)
    size, zp = pins.phi.shape
    design = batch_shape(gear, mod)
    motion = _generating_motion(gear, mod, design)
    kappa, coef, phi1, phi2 = _relief_pieces(mod, design)
    table = np.column_stack([motion[k] for k in ("radius", "ecc", "k1", "rotation", "base")])
    rows = np.arange(size) if motion["radius"].size == size else np.zeros(size, np.int64)
    # always a fresh writable array: a read-only view is another numba type, i.e. another compilation of the kernel
    full = lambda v, dtype=np.float64: np.array(np.broadcast_to(v, (size, zp)), dtype=dtype, order="C")
    polar = full(np.arctan2(pins.cx, pins.cy))  # clockwise from +y, as exact._fold
    unfolded = pins.tooth is not None or per_tooth is not None
    tooth = np.zeros((size, gear.teeth if unfolded else 1))
    if pins.tooth is not None:
        tooth[:] = pins.tooth
    delta = np.zeros((size, 1 if per_tooth is None else gear.teeth, 2))
    if per_tooth is not None:
        delta[..., 0], delta[..., 1] = (flatten(v, pins.batch, (gear.teeth,)) for v in per_tooth)
    gap0, clear, beta = np.empty((size, zp)), np.empty((size, zp)), np.empty((size, zp))
    theta, converged, geometry_ok = np.empty((size, 2)), np.zeros(size, bool), np.empty(size, bool)
    if parallel is None:
        parallel = size >= PARALLEL_MIN and threading.current_thread() is threading.main_thread()
    kernel = _kernel_parallel if parallel else _kernel_serial
    kernel(table, float(motion["ratio"]), kappa, np.ascontiguousarray(coef), phi1, phi2, mod.relief is not None,
           rows, int(gear.teeth), full(np.hypot(pins.cx, pins.cy)), polar, full(pins.r_pin),
           full(pins.flank, np.int64), full(pins.lever), full(pins.base_angle), full(pins.phi), tooth, unfolded, delta,
           float(tol), int(max_iter), float(jam_limit(gear)), bool(refine_closing), gap0, clear, beta, theta, converged,
           geometry_ok)
    if not geometry_ok.all():  # every tooth's rotation in the refused samples
        bad = ~geometry_ok
        refuse_rotation(motion["rotation"][rows[bad]][:, None] + delta[bad, :, 1], np.pi / gear.teeth)
    return clearance_result(pins, gap0, clear, beta, theta, converged, max_iter=max_iter)
