"""Shared fixtures of the forward-model tests: the seed gear and study, the SPEC reference table,
and an independent brute-force geometric oracle of the exact clearance path.

Everything is located from this file, never from the working directory.  With
``--import-mode=importlib`` test modules cannot import this file, so the helpers
are handed out as fixtures (``seed``, ``spec_ref``, ``printed``, ``units``, ``nearest``,
``oracle_for``, ``spec_load``).

The oracle (:class:`Oracle`) re-implements SPEC section 2 from its text, without
calling any model function: its own relief fit (scaled ``numpy.linalg.lstsq`` of
the four conditions), its own profile formula, its own closing of the profile
(straight segments over gaps, cut at the symmetry axis where the two flanks of a
root or tip overlap) and a dense-sampling-plus-local-refinement distance from a
pin centre to every smooth piece inside the window |t - t_i| <= pi.  It reads only
plain numbers from the model's parameter dataclasses.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import brentq

from topomod.model.params import Gear, Material, Modification, Relief

REFERENCE_DIR = Path(__file__).resolve().parents[1] / "reference"

#: 1 rad in arc minutes and arc seconds (exact definitions; SPEC prints 3437.747' and 206 264.8").
ARCMIN_PER_RAD = 180.0 * 60.0 / math.pi
ARCSEC_PER_RAD = 180.0 * 3600.0 / math.pi


# --------------------------------------------------------------------------------------------
# The seed study (SPEC sections 0, 2, 3 and V6)
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Seed:
    """The seed paper's gear, material and topological modification, in internal units."""

    gear: Gear
    gear_e1: Gear
    material: Material
    relief: Relief
    topological: Modification
    classical: Modification
    rotation: float
    disc_torque: float
    band_torque: float


@pytest.fixture(scope="session")
def seed() -> Seed:
    """Seed gear z_p = 40, r_p = 114.5, r_rp = 5, a = 2.2, b = 10 mm; GCr15; T_c = 230 N*m.

    ``topological``: rotation 0.02/85.8 rad (side clearance 0.02 mm at r'_c = 85.8 mm), lsq relief
    on (pi/6, 3pi/4) with mu1 = mu2 = 0.04 mm, kappa = 5*sqrt(2).  ``classical``: the V3 case
    Dr_rp = +0.01 mm, Dr_p = -0.01 mm.  ``gear_e1``: the same gear read with the seed's K1 = a*z_c/r_p.
    """
    common = dict(pins=40, teeth=39, pin_circle_radius=114.5, pin_radius=5.0, eccentricity=2.2, face_width=10.0)
    relief = Relief(working_segment=(math.pi / 6, 3 * math.pi / 4), root_clearance=0.04, tip_clearance=0.04,
                    exponent=5 * math.sqrt(2), fit="lsq")
    rotation = 0.02 / 85.8
    return Seed(gear=Gear(**common), gear_e1=Gear(**common, k1_definition="a*zc/rp"),
                material=Material(youngs_modulus=2.06e5, poisson_ratio=0.3), relief=relief,
                topological=Modification(rotation=rotation, relief=relief),
                classical=Modification(equidistant=0.01, shift=-0.01), rotation=rotation,
                disc_torque=230_000.0, band_torque=0.03 * 230_000.0)


# --------------------------------------------------------------------------------------------
# The SPEC reference table and printed-number comparison
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def spec_ref() -> dict:
    """tests/reference/spec_checks.toml: the numbers SPEC.md prints, as printed, with their section."""
    with open(REFERENCE_DIR / "spec_checks.toml", "rb") as fh:
        return tomllib.load(fh)


def printed_tolerance(text: str) -> float:
    """Half a unit of the last printed digit of a number written as ``text`` ("296.5" -> 0.05)."""
    mantissa, _, exponent = text.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 0.5 * 10.0 ** (-decimals + (int(exponent) if exponent else 0))


def assert_printed(value, text: str, *, scale: float = 1.0, what: str = ""):
    """``value * scale`` rounds to the printed ``text``: |value*scale - text| <= half a unit of its last digit.

    That is the only tolerance a rounded published number supports: any value within it prints the
    same, any value outside it prints differently.
    """
    got = float(value) * scale
    want = float(text)
    tol = printed_tolerance(text)
    # 1e-9 relative slack only for the binary representation of the printed decimal itself
    assert abs(got - want) <= tol * (1 + 1e-9), f"{what}: got {got!r}, SPEC prints {text} (+-{tol:g})"


@pytest.fixture(scope="session")
def units():
    """(arc minutes per rad, arc seconds per rad), exact definitions."""
    return ARCMIN_PER_RAD, ARCSEC_PER_RAD


@pytest.fixture(scope="session")
def printed():
    """The :func:`assert_printed` helper."""
    return assert_printed


# --------------------------------------------------------------------------------------------
# Independent brute-force oracle of SPEC section 2 (exact definition)
# --------------------------------------------------------------------------------------------
def curve_distance(fn, lo, hi, qx, qy, *, points=4001, refine=41):
    """Smallest distance from (qx, qy) to the smooth curve ``fn(t) -> (x, y)``, t in [lo, hi], and its t.

    Dense sampling, then repeated local resampling of the two grid cells around the best sample
    until they are narrower than 1e-13 rad: the result is the minimum of the curve to machine
    precision provided the grid resolves the basin of the global minimum (the spacing here is
    below 1e-3 rad of a flank whose distance function has a single basin per pin).
    """
    ts = np.linspace(lo, hi, points)
    for _ in range(80):
        x, y = fn(ts)
        d = np.hypot(x - qx, y - qy)
        j = int(np.argmin(d))
        a, b = ts[max(j - 1, 0)], ts[min(j + 1, ts.size - 1)]
        if b - a < 1e-13:
            break
        ts = np.linspace(a, b, refine)
    return float(d[j]), float(ts[j])


@pytest.fixture(scope="session")
def nearest():
    """The :func:`curve_distance` helper."""
    return curve_distance


def _scalar(x) -> float:
    arr = np.asarray(x, dtype=float)
    if arr.size != 1:
        raise ValueError("the oracle handles one design at a time")
    return float(arr.reshape(()))


class Oracle:
    """Closed modified profile of one design and point-to-profile distance by brute force.

    ``closed_pieces(lo, hi)`` lists the smooth pieces (t_lo, t_hi, side, branch, origin) of the profile, side +1 right
    flank / -1 left flank, branch 'root' / 'work' / 'tip' of the relief.  ``gap(i, beta, phase)``
    is SPEC section 2's gap_i(beta): the distance from the centre of pin i, after the disc is
    turned by beta in the pin's closing sense, to the closed profile inside |t - t_i| <= pi, minus
    the pin radius.
    """

    coarse_points = 4001
    refine_points = 41

    def __init__(self, gear: Gear, mod: Modification):
        self.zp, self.zc = gear.pins, gear.teeth
        self.ratio = self.zp / self.zc
        self.rp = _scalar(gear.pin_circle_radius)
        self.rrp = _scalar(gear.pin_radius)
        self.a = _scalar(gear.eccentricity)
        self.rotation = _scalar(mod.rotation)
        self.radius = self.rp + _scalar(mod.shift)
        z = self.zp if gear.k1_definition == "a*zp/rp" else self.zc
        self.k1 = self.a * z / self.radius  # K1' of SPEC section 2 (E1 reading replaces it everywhere)
        self.k1_pins = self.a * z / self.rp  # K1 of the force arms, unmodified r_p
        self.base = self.rrp + _scalar(mod.equidistant)
        rel = mod.relief
        if rel is None:
            self.segment = None
            self.root_fn = self.tip_fn = None
            self.m = (0.0, 0.0)
        else:
            phi1, phi2 = (_scalar(p) for p in rel.working_segment)
            self.segment = (phi1, phi2)
            self.root_fn, self.tip_fn, self.m = self.fit(phi1, phi2, _scalar(rel.root_clearance),
                                                         _scalar(rel.tip_clearance), _scalar(rel.exponent),
                                                         rel.fit)

    # -- relief, SPEC section 2 ---------------------------------------------------------------
    @staticmethod
    def fit(phi1, phi2, mu1, mu2, kappa, fit):
        """(root(phi), tip(phi), (m1, m2)) of the named fit, computed from the SPEC text."""
        if fit == "continuous":
            root = lambda p: mu1 * np.expm1(kappa * (phi1 - p)) / np.expm1(kappa * phi1)
            tip = lambda p: mu2 * np.expm1(kappa * (p - phi2)) / np.expm1(kappa * (math.pi - phi2))
            return root, tip, (math.nan, math.nan)
        if fit == "lsq":
            points, values = [0.0, phi1, phi2, math.pi], [mu1, 0.0, 0.0, mu2]
        elif fit == "endpoints":
            points, values = [0.0, math.pi], [mu1, mu2]
        else:  # pragma: no cover - the fixture only builds known fits
            raise ValueError(fit)
        p = np.asarray(points)
        design = np.column_stack([np.exp(kappa * p), np.exp(-kappa * p)])
        norms = np.linalg.norm(design, axis=0)
        coef, *_ = np.linalg.lstsq(design / norms, np.asarray(values), rcond=None)
        m1, m2 = coef / norms
        two = lambda q: m1 * np.exp(kappa * q) + m2 * np.exp(-kappa * q)
        return two, two, (float(m1), float(m2))

    def relief(self, phi_right, branch):
        phi_right = np.asarray(phi_right, float)
        if branch == "work" or self.segment is None:
            return np.zeros_like(phi_right)
        return (self.root_fn if branch == "root" else self.tip_fn)(phi_right)

    # -- profile, SPEC section 2 ----------------------------------------------------------------
    def point(self, t, side, branch, origin):
        """Profile point(s) at parameter(s) t of a piece on ``side`` (+1 right, -1 left) [mm].

        ``origin`` = 2*pi*m is the start of the piece's tooth: the right flank has phi = t - origin,
        the left flank the mirror phi = origin + 2*pi - t (no wrap-around at the junctions).
        """
        t = np.asarray(t, float)
        phi_right = t - origin if side > 0 else origin + 2 * math.pi - t
        d = self.base + self.relief(phi_right, branch)
        dd = self.rotation * side
        s = 1 + self.k1**2 - 2 * self.k1 * np.cos(t)
        w = d / np.sqrt(s)
        big_a, big_b = self.radius - w, self.a - self.k1 * w
        x = big_a * np.sin((1 - self.ratio) * t - dd) + big_b * np.sin(self.ratio * t + dd)
        y = big_a * np.cos((1 - self.ratio) * t - dd) - big_b * np.cos(self.ratio * t + dd)
        return x, y

    def theoretical(self, t):
        """Pin-centre path (zero offset, no rotation), unshifted r_p [mm]."""
        t = np.asarray(t, float)
        i = self.ratio
        return (self.rp * np.sin((1 - i) * t) + self.a * np.sin(i * t),
                self.rp * np.cos((1 - i) * t) - self.a * np.cos(i * t))

    def _flank_pieces(self, origin, side):
        """Smooth pieces (t_lo, t_hi, side, branch, origin) of one flank of the tooth starting at ``origin``.

        Right flank: t in [origin, origin + pi], root to tip; left flank: [origin + pi, origin + 2 pi],
        tip to root.
        """
        if side > 0:
            start = origin
            if self.segment is None:
                return [(start, start + math.pi, side, "work", origin)]
            phi1, phi2 = self.segment
            return [(start, start + phi1, side, "root", origin), (start + phi1, start + phi2, side, "work", origin),
                    (start + phi2, start + math.pi, side, "tip", origin)]
        end = origin + 2 * math.pi  # the root of the next tooth
        if self.segment is None:
            return [(origin + math.pi, end, side, "work", origin)]
        phi1, phi2 = self.segment
        return [(origin + math.pi, end - phi2, side, "tip", origin), (end - phi2, end - phi1, side, "work", origin),
                (end - phi1, end, side, "root", origin)]

    def _axis_side(self, tau, x, y):
        """Signed side of points with respect to the symmetry axis through O_c at root/tip parameter tau."""
        ux, uy = self.theoretical(tau)
        return ux * y - uy * x

    def closed_pieces(self, lo, hi):
        """Smooth pieces and closing segments of the closed profile for t in [lo, hi].

        Returns (pieces, segments): pieces (t_lo, t_hi, side, branch, origin) cut at the root/tip overlap,
        segments ((ax, ay), (bx, by)) over gaps.
        """
        k0 = math.floor(lo / math.pi) - 1
        k1 = math.ceil(hi / math.pi) + 1
        raw = []
        for k in range(k0, k1):
            origin = 2 * math.pi * (k // 2)
            raw.extend(self._flank_pieces(origin, 1 if k % 2 == 0 else -1))
        pieces = [list(p) for p in raw]
        segments = []
        for n in range(len(pieces) - 1):
            a, b = pieces[n], pieces[n + 1]
            tau = a[1]
            pa = np.array(self.point(tau, *a[2:]))
            pb = np.array(self.point(tau, *b[2:]))
            if a[2] != b[2]:  # root or tip junction: gap or overlap, decided at the symmetry axis
                inside_a = self._axis_side(tau, *self.point(0.5 * (a[0] + a[1]), *a[2:]))
                inside_b = self._axis_side(tau, *self.point(0.5 * (b[0] + b[1]), *b[2:]))
                crossed_a = np.sign(self._axis_side(tau, *pa)) == -np.sign(inside_a)
                crossed_b = np.sign(self._axis_side(tau, *pb)) == -np.sign(inside_b)
                if crossed_a and crossed_b:  # both ends past the axis: overlap, keep the inner envelope
                    fa = lambda t: self._axis_side(tau, *self.point(t, *a[2:]))
                    fb = lambda t: self._axis_side(tau, *self.point(t, *b[2:]))
                    a[1] = brentq(fa, 0.5 * (a[0] + a[1]), a[1], xtol=1e-15, rtol=1e-15)
                    b[0] = brentq(fb, b[0], 0.5 * (b[0] + b[1]), xtol=1e-15, rtol=1e-15)
                    pa = np.array(self.point(a[1], *a[2:]))
                    pb = np.array(self.point(b[0], *b[2:]))
            if np.hypot(*(pa - pb)) > 0:
                segments.append((tau, pa, pb))
        keep = [p for p in pieces if p[1] > lo and p[0] < hi]
        clipped = [(max(p[0], lo), min(p[1], hi), *p[2:]) for p in keep]
        segs = [(pa, pb) for tau, pa, pb in segments if lo <= tau <= hi]
        return clipped, segs

    # -- distance -----------------------------------------------------------------------------
    def _piece_distance(self, piece, qx, qy):
        lo, hi, side, branch, origin = piece
        return curve_distance(lambda t: self.point(t, side, branch, origin), lo, hi, qx, qy,
                              points=self.coarse_points, refine=self.refine_points)

    @staticmethod
    def _segment_distance(pa, pb, qx, qy):
        e = pb - pa
        s = np.clip(((qx - pa[0]) * e[0] + (qy - pa[1]) * e[1]) / (e @ e), 0.0, 1.0)
        return float(np.hypot(pa[0] + s * e[0] - qx, pa[1] + s * e[1] - qy))

    def distance(self, qx, qy, t_centre, half_window=math.pi):
        """Distance from (qx, qy) (disc frame) to the closed profile within |t - t_centre| <= half_window."""
        pieces, segs = self.closed_pieces(t_centre - half_window, t_centre + half_window)
        best = min(self._piece_distance(p, qx, qy)[0] for p in pieces)
        for pa, pb in segs:
            best = min(best, self._segment_distance(pa, pb, qx, qy))
        return best

    def pin_centre(self, i, phase=0.0, dx=0.0, dy=0.0):
        """Crank-frame centre of pin i at crank phase ``phase`` (SPEC section 0) [mm]."""
        phi = 2 * math.pi * i / self.zp + phase
        return self.rp * math.sin(phi) + dx, self.rp * math.cos(phi) - self.a + dy

    @staticmethod
    def to_disc(x, y, angle):
        """Crank-frame point seen from the disc turned clockwise by ``angle`` [rad]."""
        c, s = math.cos(angle), math.sin(angle)
        return x * c - y * s, x * s + y * c

    def flank(self, i, phase=0.0):
        m = (2 * math.pi * i / self.zp + phase) % (2 * math.pi)
        return 1 if 1e-12 < m < math.pi - 1e-12 else (-1 if math.pi + 1e-12 < m < 2 * math.pi - 1e-12 else 0)

    def gap(self, i, beta=0.0, phase=0.0, *, dx=0.0, dy=0.0, radius_delta=0.0, disc_dx=0.0, disc_dy=0.0):
        """gap_i(beta) of SPEC section 2 [mm]; beta in the closing sense of the pin's flank."""
        sense = self.flank(i, phase) or 1
        cx, cy = self.pin_centre(i, phase, dx, dy)
        qx, qy = self.to_disc(cx - disc_dx, cy - disc_dy, self.ratio * phase + sense * beta)
        t_i = -2 * math.pi * i * self.zc / self.zp + phase
        return self.distance(qx, qy, t_i) - (self.rrp + radius_delta)

    def arm(self, i, phase=0.0):
        """|l_i| = r'_c |sin phi_i| / sqrt(S_i) with the unmodified K1 [mm]."""
        phi = 2 * math.pi * i / self.zp + phase
        s = 1 + self.k1_pins**2 - 2 * self.k1_pins * math.cos(phi)
        return self.a * self.zc * abs(math.sin(phi)) / math.sqrt(s)

    def closing_angle(self, i, phase=0.0, **errors):
        """Root beta_i of gap_i(beta) = 0 by Brent's method, bracketed around g0/l [rad]."""
        return self.closing_root(lambda b: self.gap(i, b, phase, **errors), self.arm(i, phase), f"pin {i}")

    @staticmethod
    def closing_root(f, arm, what):
        """Root of a gap ``f(beta)`` that decreases with beta, by Brent's method in a bracket grown around
        f(0)/arm [rad] (``what`` names the gap in the error)."""
        guess = f(0.0) / arm
        lo, hi = min(0.0, 2 * guess), max(0.0, 2 * guess)
        for _ in range(20):
            if f(lo) >= 0:
                break
            lo -= abs(guess) + 1e-6
        for _ in range(20):
            if f(hi) <= 0:
                break
            hi += abs(guess) + 1e-6
        else:
            raise ValueError(f"gap of {what} does not close within {hi} rad")
        return brentq(f, lo, hi, xtol=1e-16, rtol=1e-14)


@pytest.fixture(scope="session")
def oracle_for():
    """Factory ``oracle_for(gear, mod)`` -> :class:`Oracle` (one scalar design)."""
    return Oracle


# --------------------------------------------------------------------------------------------
# Independent reference of the load distribution (SPEC section 3), seed gear and material
# --------------------------------------------------------------------------------------------
def rho_spec(phi, k1=2.2 * 40 / 114.5, rp=114.5, r_rp=5.0, zp=40):
    """SPEC section 1 curvature radius of the actual profile, + concave [mm]."""
    s = 1 + k1**2 - 2 * k1 * np.cos(phi)
    return rp * s**1.5 / (k1 * (1 + zp) * np.cos(phi) - (1 + zp * k1**2)) + r_rp


SEED_COMPLIANCE = 2 * (1 - 0.3**2) / 2.06e5


def approach_spec(force, rho, *, const=2 / 3, b=10.0, r_rp=5.0, c_factor=4 / math.pi, compliance=SEED_COMPLIANCE):
    """SPEC section 3: W = [2(1-nu^2)/E][F/(pi b)][C + ln(16 r_rp |rho| / c^2)], c^2 = c_factor [..](F/b) R*."""
    r_star = 1 / (1 / r_rp - 1 / rho)
    c2 = c_factor * compliance * force / b * r_star
    return compliance * force / (math.pi * b) * (const + np.log(16 * r_rp * abs(rho) / c2))


def reference_load(lever, clear, torque, *, const=2 / 3, k1=2.2 * 40 / 114.5, rc=2.2 * 39):
    """F_max of SPEC section 3 by Brent's method on the seed gear: the scalar torque balance
    sum over delta_i > Delta_i of F_max (delta_i - Delta_i)/delta_max l_i = T, delta_max = W(F_max)
    with rho = rho(phi0).  ``lever`` |l_i| and ``clear`` Delta_i (NaN: not loaded).
    Returns (F_max, delta_max, F_i).
    """
    lever = np.asarray(lever, float)
    clear = np.asarray(clear, float)
    ok = np.isfinite(clear) & (lever > 0)
    lev, clr = lever[ok], clear[ok]
    rho0 = rho_spec(math.acos(k1), k1=k1)
    w = lambda f: approach_spec(f, rho0, const=const)

    def h(log_f):
        f = math.exp(log_f)
        dmax = w(f)
        return f / dmax * np.sum(np.maximum(lev / rc * dmax - clr, 0.0) * lev) - torque

    lo = math.log(torque / np.sum(lev**2 / rc))
    f_max = math.exp(brentq(h, lo, lo + 10, xtol=1e-15, rtol=1e-15))
    dmax = w(f_max)
    forces = np.zeros_like(lever)
    forces[ok] = f_max * np.maximum(lev / rc * dmax - clr, 0.0) / dmax
    return f_max, dmax, forces


@pytest.fixture(scope="session")
def spec_load():
    """Namespace of the load-distribution reference: rho_spec, approach_spec, reference_load."""
    return SimpleNamespace(rho_spec=rho_spec, approach_spec=approach_spec, reference_load=reference_load,
                           compliance=SEED_COMPLIANCE)
