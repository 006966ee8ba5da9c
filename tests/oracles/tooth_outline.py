"""Independent geometric oracle of the profile deviation of a ground and mounted cycloid disc.

Built from ``SPEC.md`` sections 0-2 and the sign conventions of ``data/README.md`` only; it imports
nothing from the project (``model``, ``study``, ``inference``, ``topomod``) and uses numpy and scipy.

A trace point is (tooth k = 1..z_c, flank f = +1 right / -1 left, mesh angle phi in [0, pi]).  Its
nominal point P is the point of the standard profile (SPEC section 1, offset r_rp, no modification) at
t = 2 pi (k-1) + phi (right flank) or t = 2 pi (k-1) + 2 pi - phi (left flank), and n is the outward unit
normal there, n = (dy/dt, -dx/dt)/|dP/dt|.  The deviation is the signed distance s along n from P to
the ground surface (``P + s n`` on the surface; + = outward = excess material, ISO sign), in mm.

The ground surface is the modified profile of SPEC section 2 (equidistant, shift with K1' recomputed,
per-flank rotation, topological tip/root relief added to the offset), closed as SPEC section 2 says
(inner envelope at the tip: both flanks cut at their crossing; straight segments over the root gap and
over the relief steps), turned clockwise about the origin by the alignment angle and translated by the
mounting offset.

Method: the closed outline of the tooth (plus the root-side halves of the neighbour teeth' flanks) is a
polyline whose vertices lie exactly on the smooth pieces of the modified profile; consecutive pieces
are joined by the straight polyline segment between their end vertices (this closes the root gap and
the relief steps).  The tip crossing is located on polylines and refined by a 2-D Newton iteration on
the exact flank formulas (complex-step derivatives).  The normal line of each trace point is
intersected with the polyline; a hit on a segment lying on a smooth piece is refined by Brent's method
on the exact flank formula between the two vertices, a hit on a straight closing segment is exact.  The
hit with the smallest |s| (< 0.5 mm) is returned.
"""

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from scipy.optimize import brentq

TWO_PI = 2.0 * math.pi
SEGMENT_TOL = 1e-12  # rad: the working segment [phi1, phi2] is closed up to this tolerance
MAX_DEVIATION = 0.5  # mm: hits farther than this along the normal are ignored
DEFAULT_VERTICES = 20000  # polyline vertices per flank (bracketing only; hits are refined exactly)
JUNCTION_WINDOW = math.radians(45.0)  # mesh-angle window searched for the tip/root crossing

__all__ = ["deviation", "relief_coefficients", "tooth_outline", "standard_point", "standard_normal",
           "relief_value", "tip_crossing_phi"]


# --------------------------------------------------------------------------------------------------
# gear, formulas


@dataclass(frozen=True)
class _Gear:
    zp: int
    zc: int
    rp: float
    rrp: float
    a: float

    @property
    def K1(self) -> float:
        return self.a * self.zp / self.rp

    @property
    def iH(self) -> float:
        return self.zp / self.zc

    @property
    def one_minus_iH(self) -> float:
        return (self.zc - self.zp) / self.zc

    def check(self) -> None:
        if not (self.zp > 0 and self.zc > 0 and self.rp > 0 and self.rrp >= 0 and self.a > 0):
            raise ValueError("invalid gear")
        if self.K1 >= 1.0:
            raise ValueError(f"K1 = {self.K1} >= 1")


def _curve(t, gear: _Gear, R, K, rho, dd):
    """SPEC section 2 flank formula: pin-circle radius R, K1' = K, offset rho (may vary), rotation dd.

    Works on float or complex arrays (complex-step derivatives)."""
    S = 1.0 + K * K - 2.0 * K * np.cos(t)
    q = rho / np.sqrt(S)
    A = R - q
    B = gear.a - K * q
    th1 = gear.one_minus_iH * t - dd
    th2 = gear.iH * t + dd
    return A * np.sin(th1) + B * np.sin(th2), A * np.cos(th1) - B * np.cos(th2)


def standard_point(t, gear: _Gear):
    """Point of the standard profile (SPEC section 1) at parameter t."""
    return _curve(np.asarray(t, float), gear, gear.rp, gear.K1, gear.rrp, 0.0)


def standard_normal(t, gear: _Gear):
    """Outward unit normal (dy/dt, -dx/dt)/|dP/dt| of the standard profile, analytic derivative."""
    t = np.asarray(t, float)
    K, r = gear.K1, gear.rrp
    S = 1.0 + K * K - 2.0 * K * np.cos(t)
    q = r / np.sqrt(S)
    dq = -r * K * np.sin(t) * S ** -1.5
    A, dA = gear.rp - q, -dq
    B, dB = gear.a - K * q, -K * dq
    w1, w2 = gear.one_minus_iH, gear.iH
    th1, th2 = w1 * t, w2 * t
    dx = dA * np.sin(th1) + A * w1 * np.cos(th1) + dB * np.sin(th2) + B * w2 * np.cos(th2)
    dy = dA * np.cos(th1) - A * w1 * np.sin(th1) - dB * np.cos(th2) + B * w2 * np.sin(th2)
    norm = np.hypot(dx, dy)
    return dy / norm, -dx / norm


# --------------------------------------------------------------------------------------------------
# relief


def _parse_relief(relief):
    if relief is None:
        return None
    r = dict(relief)
    out = {
        "phi1": float(r["phi1"]), "phi2": float(r["phi2"]), "mu1": float(r["mu1"]),
        "mu2": float(r["mu2"]), "kappa": float(r["kappa"]), "fit": str(r.get("fit", "lsq")),
    }
    if out["fit"] not in ("lsq", "endpoints", "continuous"):
        raise ValueError(f"unknown relief fit {out['fit']!r}")
    if not (0.0 <= out["phi1"] <= out["phi2"] <= math.pi):
        raise ValueError("need 0 <= phi1 <= phi2 <= pi")
    return out


def relief_coefficients(relief):
    """(m1, m2) [mm] of m1 e^(kappa phi) + m2 e^(-kappa phi) for the 'lsq' and 'endpoints' fits,
    None for 'continuous' (or for no relief)."""
    r = _parse_relief(relief)
    if r is None or r["fit"] == "continuous":
        return None
    k = r["kappa"]
    if r["fit"] == "lsq":
        phis = np.array([0.0, r["phi1"], r["phi2"], math.pi])
        target = np.array([r["mu1"], 0.0, 0.0, r["mu2"]])
    else:
        phis = np.array([0.0, math.pi])
        target = np.array([r["mu1"], r["mu2"]])
    M = np.column_stack([np.exp(k * phis), np.exp(-k * phis)])
    scale = np.abs(M).max(axis=0)  # column scaling: e^(kappa pi) ~ 4e9 for the seed
    sol = np.linalg.lstsq(M / scale, target, rcond=None)[0] / scale
    return float(sol[0]), float(sol[1])


def _relief_branches(r):
    """Functions of phi (float or complex arrays) on the root branch (phi < phi1) and the tip branch
    (phi > phi2)."""
    k = r["kappa"]
    if r["fit"] == "continuous":
        p1, p2, mu1, mu2 = r["phi1"], r["phi2"], r["mu1"], r["mu2"]
        den1 = math.expm1(k * p1)
        den2 = math.expm1(k * (math.pi - p2))

        def root(phi):
            return mu1 * (np.exp(k * (p1 - phi)) - 1.0) / den1 if den1 != 0 else 0.0 * phi

        def tip(phi):
            return mu2 * (np.exp(k * (phi - p2)) - 1.0) / den2 if den2 != 0 else 0.0 * phi

        return root, tip
    m1, m2 = relief_coefficients(r)

    def two_term(phi):
        return m1 * np.exp(k * phi) + m2 * np.exp(-k * phi)

    return two_term, two_term


def relief_value(phi, relief):
    """Delta r_rp(phi) [mm] on the right flank, phi in [0, pi] (the left flank is the mirror)."""
    phi = np.asarray(phi, float)
    r = _parse_relief(relief)
    if r is None:
        return np.zeros_like(phi)
    root, tip = _relief_branches(r)
    out = np.zeros_like(phi)
    lo = phi < r["phi1"] - SEGMENT_TOL
    hi = phi > r["phi2"] + SEGMENT_TOL
    out[lo] = root(phi[lo])
    out[hi] = tip(phi[hi])
    return out


# --------------------------------------------------------------------------------------------------
# smooth pieces of the modified profile


@dataclass
class _Piece:
    """One smooth piece of a flank: parameter range [u0, u1] in t, point function fun(t)."""

    tooth: int
    flank: int
    branch: str
    u0: float
    u1: float
    fun: Callable = field(repr=False)

    def xy(self, t):
        return self.fun(t)

    def dxy(self, t):
        h = 1e-30
        x, y = self.fun(np.asarray(t, float) + 1j * h)
        return np.imag(x) / h, np.imag(y) / h


@dataclass(frozen=True)
class _Mods:
    rotation: float = 0.0
    equidistant: float = 0.0
    shift: float = 0.0
    relief: dict | None = None


def _flank_pieces(gear: _Gear, mods: _Mods, tooth: int, flank: int, phi_max: float = math.pi):
    """Smooth pieces of one flank in order of increasing t, restricted to mesh angle [0, phi_max]."""
    R = gear.rp + mods.shift
    K = gear.a * gear.zp / R
    if K >= 1.0:
        raise ValueError("K1' >= 1 after the shift")
    dd = mods.rotation * flank
    base = TWO_PI * (tooth - 1)
    r = _parse_relief(mods.relief)
    rho0 = gear.rrp + mods.equidistant

    def mesh_phi(t):
        return (t - base) if flank > 0 else (TWO_PI - (t - base))

    def make(branch_fun):
        if branch_fun is None:
            def fun(t):
                return _curve(t, gear, R, K, rho0, dd)
        else:
            def fun(t):
                return _curve(t, gear, R, K, rho0 + branch_fun(mesh_phi(t)), dd)
        return fun

    if r is None:
        spans = [("none", 0.0, math.pi, None)]
    else:
        root, tip = _relief_branches(r)
        spans = [("root", 0.0, r["phi1"], root), ("work", r["phi1"], r["phi2"], None),
                 ("tip", r["phi2"], math.pi, tip)]
    pieces = []
    for name, p_lo, p_hi, bfun in spans:
        p_hi = min(p_hi, phi_max)
        if p_hi - p_lo <= 0.0:
            continue
        if flank > 0:
            u0, u1 = base + p_lo, base + p_hi
        else:
            u0, u1 = base + TWO_PI - p_hi, base + TWO_PI - p_lo
        pieces.append(_Piece(tooth, flank, name, u0, u1, make(bfun)))
    if flank < 0:
        pieces.reverse()
    return pieces


def _piece_params(p: _Piece, n: int, cluster_start=True, cluster_end=True):
    """Parameters of the polyline vertices of a piece: uniform, plus geometric clustering at the ends
    (exact end points included)."""
    L = p.u1 - p.u0
    s = list(np.linspace(0.0, 1.0, max(n, 2)))
    g = np.logspace(-10, -1, 46)
    if cluster_start:
        s += list(g)
    if cluster_end:
        s += list(1.0 - g)
    s = np.unique(np.clip(np.array(s), 0.0, 1.0))
    u = p.u0 + L * s
    u[0], u[-1] = p.u0, p.u1
    return u


# --------------------------------------------------------------------------------------------------
# junctions (tip crossing / root gap)


def _chain_polyline(pieces, n_per_piece, window, at_end):
    """Polyline of a chain restricted to the parameter window of length `window` at its end (at_end)
    or start; returns vertices, piece indices and parameters."""
    xs, ys, idx, us = [], [], [], []
    if at_end:
        lim = pieces[-1].u1 - window
    else:
        lim = pieces[0].u0 + window
    for i, p in enumerate(pieces):
        if at_end and p.u1 <= lim:
            continue
        if not at_end and p.u0 >= lim:
            continue
        q = _Piece(p.tooth, p.flank, p.branch, max(p.u0, lim) if at_end else p.u0,
                   p.u1 if at_end else min(p.u1, lim), p.fun)
        u = _piece_params(q, n_per_piece)
        x, y = p.xy(u)
        xs.append(x), ys.append(y), idx.append(np.full(u.size, i)), us.append(u)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(idx), np.concatenate(us)


def _segment_crossings(ax, ay, bx, by):
    """All crossings of polyline a with polyline b: list of (segment i of a, r in [0,1], segment j of
    b, s in [0,1])."""
    p = np.column_stack([ax[:-1], ay[:-1]])
    d = np.column_stack([np.diff(ax), np.diff(ay)])
    q = np.column_stack([bx[:-1], by[:-1]])
    e = np.column_stack([np.diff(bx), np.diff(by)])
    # bounding-box prefilter
    amin = np.minimum(p, p + d)
    amax = np.maximum(p, p + d)
    bmin = np.minimum(q, q + e)
    bmax = np.maximum(q, q + e)
    out = []
    chunk = 512
    for i0 in range(0, p.shape[0], chunk):
        sl = slice(i0, i0 + chunk)
        ov = ((amin[sl, None, 0] <= bmax[None, :, 0]) & (bmin[None, :, 0] <= amax[sl, None, 0])
              & (amin[sl, None, 1] <= bmax[None, :, 1]) & (bmin[None, :, 1] <= amax[sl, None, 1]))
        ii, jj = np.nonzero(ov)
        if ii.size == 0:
            continue
        ii = ii + i0
        pq = q[jj] - p[ii]
        den = d[ii, 0] * e[jj, 1] - d[ii, 1] * e[jj, 0]
        ok = den != 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (pq[:, 0] * e[jj, 1] - pq[:, 1] * e[jj, 0]) / den
            s = (pq[:, 0] * d[ii, 1] - pq[:, 1] * d[ii, 0]) / den
        good = ok & (r >= 0.0) & (r <= 1.0) & (s >= 0.0) & (s <= 1.0)
        out += list(zip(ii[good], r[good], jj[good], s[good]))
    return out


def _newton_crossing(pa: _Piece, ua, pb: _Piece, ub):
    """Crossing G_a(ua) = G_b(ub) of two smooth pieces by 2-D Newton (complex-step Jacobian)."""
    for _ in range(100):
        xa, ya = pa.xy(ua)
        xb, yb = pb.xy(ub)
        Fx, Fy = float(xa - xb), float(ya - yb)
        dxa, dya = pa.dxy(ua)
        dxb, dyb = pb.dxy(ub)
        J = np.array([[float(dxa), -float(dxb)], [float(dya), -float(dyb)]])
        du = np.linalg.solve(J, [-Fx, -Fy])
        ua, ub = ua + du[0], ub + du[1]
        if abs(du[0]) < 1e-15 * (1 + abs(ua)) and abs(du[1]) < 1e-15 * (1 + abs(ub)):
            break
    xa, ya = pa.xy(ua)
    xb, yb = pb.xy(ub)
    if math.hypot(float(xa - xb), float(ya - yb)) > 1e-11:
        raise RuntimeError("tip/root crossing: Newton did not converge")
    return float(ua), float(ub)


def _join(A, B):
    """Junction of chain A (ending) and chain B (starting): if their end pieces cross, cut both at
    the crossing (inner envelope, in place); otherwise leave them (the polyline closes the gap with a
    straight segment).  Returns the crossing point's parameters or None."""
    ea = np.array(A[-1].xy(A[-1].u1), float)
    sb = np.array(B[0].xy(B[0].u0), float)
    if math.hypot(*(ea - sb)) < 1e-12:
        return None  # the flanks meet (no rotation): nothing to cut, no gap
    ax, ay, ai, au = _chain_polyline(A, 1500, JUNCTION_WINDOW, at_end=True)
    bx, by, bi, bu = _chain_polyline(B, 1500, JUNCTION_WINDOW, at_end=False)
    hits = _segment_crossings(ax, ay, bx, by)
    if not hits:
        return None
    # the crossing nearest the junction
    best = None
    for i, r, j, s in hits:
        ua = au[i] + r * (au[i + 1] - au[i])
        ub = bu[j] + s * (bu[j + 1] - bu[j])
        key = (A[-1].u1 - ua) + (ub - B[0].u0)
        if best is None or key < best[0]:
            best = (key, i, ua, j, ub)
    _, i, ua, j, ub = best
    if ai[i] != ai[i + 1] or bi[j] != bi[j + 1]:
        raise NotImplementedError("the flanks cross on a straight closing segment")
    ia, ib = int(ai[i]), int(bi[j])
    ua, ub = _newton_crossing(A[ia], ua, B[ib], ub)
    if not (A[ia].u0 - 1e-12 <= ua <= A[ia].u1 + 1e-12 and B[ib].u0 - 1e-12 <= ub <= B[ib].u1 + 1e-12):
        raise RuntimeError("crossing outside the pieces")
    del A[ia + 1:]
    A[ia].u1 = min(ua, A[ia].u1)
    del B[:ib]
    B[0].u0 = max(ub, B[0].u0)
    return ua, ub


def _tooth_pieces(gear: _Gear, mods: _Mods, tooth: int, neighbours: bool = True):
    """Ordered smooth pieces (increasing t) of the closed outline of `tooth`, with the root halves of
    the neighbour flanks (left flank of tooth-1, right flank of tooth+1) when neighbours is True."""
    half = math.pi / 2
    left_prev = _flank_pieces(gear, mods, tooth - 1, -1, half)
    right = _flank_pieces(gear, mods, tooth, +1)
    left = _flank_pieces(gear, mods, tooth, -1)
    right_next = _flank_pieces(gear, mods, tooth + 1, +1, half)
    _join(left_prev, right)   # root of tooth
    _join(right, left)        # tip
    _join(left, right_next)   # root of tooth + 1
    if neighbours:
        return left_prev + right + left + right_next
    return right + left


@dataclass
class _Outline:
    x: np.ndarray
    y: np.ndarray
    u: np.ndarray
    piece: np.ndarray
    pieces: list


def _outline(gear, mods, tooth, vertices, neighbours=True):
    pieces = _tooth_pieces(gear, mods, tooth, neighbours)
    xs, ys, us, ids = [], [], [], []
    for i, p in enumerate(pieces):
        # vertices per piece in proportion to its share of a flank (pi in t)
        n = max(64, int(math.ceil(vertices * (p.u1 - p.u0) / math.pi)))
        u = _piece_params(p, n)
        x, y = p.xy(u)
        xs.append(x), ys.append(y), us.append(u), ids.append(np.full(u.size, i))
    return _Outline(np.concatenate(xs), np.concatenate(ys), np.concatenate(us),
                    np.concatenate(ids), pieces)


# --------------------------------------------------------------------------------------------------
# line / outline intersection


def _hit(ol: _Outline, P, n, refine=True):
    """Smallest-|s| intersection of the line P + s n with the outline polyline (disc frame).

    refine=False keeps the plain polyline intersection (no refinement on the exact curve): used only
    to measure the polyline's own convergence."""
    px, py = P
    nx, ny = n
    f = nx * (ol.y - py) - ny * (ol.x - px)
    cands = []
    zero = np.nonzero(np.abs(f) <= 1e-14)[0]
    for j in zero:
        cands.append((ol.x[j] - px) * nx + (ol.y[j] - py) * ny)
    sc = np.nonzero(f[:-1] * f[1:] < 0.0)[0]
    if sc.size:
        w = f[sc] / (f[sc] - f[sc + 1])
        qx = ol.x[sc] + w * (ol.x[sc + 1] - ol.x[sc])
        qy = ol.y[sc] + w * (ol.y[sc + 1] - ol.y[sc])
        slin = (qx - px) * nx + (qy - py) * ny
        for j, sl in zip(sc[np.abs(slin) < MAX_DEVIATION + 0.1], slin[np.abs(slin) < MAX_DEVIATION + 0.1]):
            if ol.piece[j] != ol.piece[j + 1] or not refine:
                cands.append(sl)  # straight closing segment: linear interpolation is exact
                continue
            p = ol.pieces[ol.piece[j]]

            def g(t, p=p):
                x, y = p.xy(t)
                return nx * (y - py) - ny * (x - px)

            t = brentq(g, ol.u[j], ol.u[j + 1], xtol=1e-15, rtol=8.9e-16, maxiter=200)
            x, y = p.xy(t)
            cands.append((x - px) * nx + (y - py) * ny)
    cands = [float(c) for c in cands if abs(c) < MAX_DEVIATION]
    if not cands:
        return math.nan
    return min(cands, key=abs)


# --------------------------------------------------------------------------------------------------
# public API


def _setup(pins, teeth, pin_circle_radius, pin_radius, eccentricity, rotation, equidistant, shift, relief):
    gear = _Gear(int(pins), int(teeth), float(pin_circle_radius), float(pin_radius), float(eccentricity))
    gear.check()
    mods = _Mods(float(rotation), float(equidistant), float(shift), _parse_relief(relief))
    return gear, mods


def _flank_sign(f):
    if isinstance(f, str):
        f = {"right": 1, "left": -1}[f.strip().lower()]
    f = int(f)
    if f not in (1, -1):
        raise ValueError("flank must be +1 (right) or -1 (left)")
    return f


def nominal_parameter(tooth, flank, phi):
    """Profile parameter t of the nominal point."""
    base = TWO_PI * (np.asarray(tooth, float) - 1.0)
    phi = np.asarray(phi, float)
    return np.where(np.asarray(flank) > 0, base + phi, base + TWO_PI - phi)


def deviation(tooth, flank, phi, *, pins, teeth, pin_circle_radius, pin_radius, eccentricity,
              rotation=0.0, equidistant=0.0, shift=0.0, relief=None, alignment=0.0,
              offset_x=0.0, offset_y=0.0, vertices=DEFAULT_VERTICES, refine=True):
    """Normal deviation [mm] (ISO sign, + = excess material) of the ground and mounted disc from the
    standard profile at the trace points (tooth, flank, phi); arrays of equal length.

    vertices: polyline vertices per flank (they only bracket the hits, which are refined on the exact
    flank formula; refine=False returns the plain polyline intersection instead).  A point whose
    normal line meets the surface nowhere within 0.5 mm gets NaN."""
    gear, mods = _setup(pins, teeth, pin_circle_radius, pin_radius, eccentricity, rotation,
                        equidistant, shift, relief)
    tooth = np.atleast_1d(np.asarray(tooth, int))
    flank = np.atleast_1d(np.array([_flank_sign(f) for f in np.atleast_1d(flank)], int))
    phi = np.atleast_1d(np.asarray(phi, float))
    tooth, flank, phi = np.broadcast_arrays(tooth, flank, phi)
    if np.any((phi < 0) | (phi > math.pi)):
        raise ValueError("phi must lie in [0, pi]")
    if np.any((tooth < 1) | (tooth > gear.zc)):
        raise ValueError("tooth must lie in 1..z_c")
    t = nominal_parameter(tooth, flank, phi)
    Px, Py = standard_point(t, gear)
    nx, ny = standard_normal(t, gear)
    if np.any(nx * Px + ny * Py <= 0.0):
        raise AssertionError("normal does not point away from the disc centre")
    # the mounted surface is C(G) + e (C: clockwise turn by alpha); map the lines back to the disc
    ca, sa = math.cos(alignment), math.sin(alignment)
    qx, qy = Px - offset_x, Py - offset_y
    Pdx, Pdy = qx * ca - qy * sa, qx * sa + qy * ca      # C^-1: counterclockwise turn by alpha
    ndx, ndy = nx * ca - ny * sa, nx * sa + ny * ca
    out = np.empty(t.size)
    for k in np.unique(tooth):
        ol = _outline(gear, mods, int(k), vertices)
        for j in np.nonzero(tooth == k)[0]:
            out[j] = _hit(ol, (Pdx[j], Pdy[j]), (ndx[j], ndy[j]), refine)
    return out


def tooth_outline(tooth=1, *, pins, teeth, pin_circle_radius, pin_radius, eccentricity,
                  rotation=0.0, equidistant=0.0, shift=0.0, relief=None, alignment=0.0,
                  offset_x=0.0, offset_y=0.0, vertices=DEFAULT_VERTICES, neighbours=False):
    """(x, y) [mm] of the closed outline polyline of one tooth of the ground and mounted disc, in
    order of increasing t: right flank from the root (start of the root gap segment) to the tip
    crossing, left flank to the next root.  With neighbours=True the root halves of the adjacent
    flanks of the neighbour teeth are included (the root gaps then appear as straight segments)."""
    gear, mods = _setup(pins, teeth, pin_circle_radius, pin_radius, eccentricity, rotation,
                        equidistant, shift, relief)
    ol = _outline(gear, mods, int(tooth), vertices, neighbours=neighbours)
    ca, sa = math.cos(alignment), math.sin(alignment)
    x = ol.x * ca + ol.y * sa + offset_x
    y = -ol.x * sa + ol.y * ca + offset_y
    return x, y


def tip_crossing_phi(tooth=1, **gear_and_mods):
    """Mesh angle of the tip crossing on the right flank (pi when the flanks do not overlap)."""
    gear, mods = _setup(**gear_and_mods)
    right = _flank_pieces(gear, mods, tooth, +1)
    left = _flank_pieces(gear, mods, tooth, -1)
    res = _join(right, left)
    if res is None:
        return math.pi
    return res[0] - TWO_PI * (tooth - 1)
