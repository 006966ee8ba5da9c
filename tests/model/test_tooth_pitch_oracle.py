"""Per-tooth pitch errors in the exact clearance (``tooth_rotation``) against an independent oracle.

Contract checked.  ``topomod.model.exact.exact_clearance`` (numpy reference) and
``topomod.model.exact_kernel.exact_clearance`` (compiled kernel) take ``tooth_rotation`` [rad], broadcast to
``batch + (z_c,)``: column k-1 turns tooth k of the disc clockwise (SPEC section 0) about O_c.  Tooth k is the
part of the closed modified profile (SPEC section 2) with profile parameter t in [2 pi (k-1), 2 pi k): its two
flanks, its relief-step segments, its tip junction, and at each of its roots the half of the root closing
segment on its own side of the root symmetry axis.  gap_i(beta) is the distance from the centre of pin i, with
the disc turned by beta in the pin's closing sense, to the union of the turned teeth, minus the pin radius; the
sliver left open between two root halves of different rotations belongs to no tooth.

The oracle (:class:`ToothPitchOracle`) shares nothing with the model but the SPEC text: it is built on
conftest's :class:`Oracle` (written from SPEC section 2 alone, never calling a model function) and on nothing
else.  It takes ``Oracle.closed_pieces`` over one tooth's parameter range, keeps the pieces whose tooth origin is
that tooth's, splits each root closing segment where it crosses the root axis (found from the sign of the cross
product with the axis direction ``Oracle.theoretical(tau)``; checked to be the segment's midpoint, the two root
ends being mirror images), and measures distances with conftest's dense-sampling piece distance and a
point-to-segment distance.  A tooth turned clockwise by g is measured by turning the pin centre into that
tooth's frame with ``Oracle.to_disc`` at the disc angle plus g (a disc turned clockwise by g sees a fixed point
(x, y) at (x cos g - y sin g, x sin g + y cos g), the inverse of SPEC section 0's clockwise turn
(x cos g + y sin g, -x sin g + y cos g)).  The facing tooth (the one whose parameter range holds the pin's
nominal contact parameter t_i) and its two neighbours are searched; the next teeth are a pitch (~17 mm)
further away, and five teeth give the same result (self-check).  From the model it reads only plain numbers of
the parameter dataclasses and, in the comparisons, the engines' outputs.

Self-checks that need no model (test_oracle_*): (a) all teeth turned by one g is the nominal disc turned by g,
gap_i(beta; g) = gap_i(beta + sense_i g; 0), which a wrong sign of g would miss by 2 g l_i; (b) one tooth turned
by g changes the gap of exactly the pins whose nearest point lies on it, in the sense of SPEC section 5's
first-order -g l_i (and by it, within 5 %, where the nearest point is on a working piece), and leaves every other
gap unchanged to the last bit.  (b) checks the sign convention independently of the frame algebra above.

Engine checks (test_engines_match_per_tooth_oracle, and test_per_tooth_differs_from_whole_disc_turn at its
phase): every flank pin's g0 and Delta_i (the oracle's gap at the engine's own theta); theta of each flank is the
smallest oracle root: no flank pin's oracle gap at theta is below -1e-9 mm (gap_i decreases with beta), and theta
equals the smallest Brent root among the three pins of smallest g0/|l| and the pin left with the least gap; the
closing angles of those pins and of a root-relief pin (~20 deg) per flank; NaN for pins of neither flank.  No
compared pin may have its nearest point at a root half's axis end (the open sliver, where the definition is
thin): the oracle asserts it.  Such positions exist: with sigma 2e-4 on the mixed design, about a quarter of
the root pins within 0.4 deg of a root have their nearest point there (the engines, compared outside this file,
agree with the oracle there too, to 3e-14 mm); they are left out, not asserted.

Measured agreement with both engines (at 40bfd31): g0 and Delta_i <= 1.9e-12 mm, theta <= 2e-14 rad, closing
angles <= 7.8e-12 mm / |l_i|; the root pin over 39 teeth (mixed design, sigma 2e-4) 2.8e-14 mm.

Tolerances. Gaps and clearances: 1e-9 mm, as test_exact.py: the oracle resolves the distance to ~2e-12 mm, and 1e-9
mm is 1e-3 of the 1 um scale of the clearances and 30x below the smallest margin of the seed study (SPEC V6).
Angles: max(1e-9 mm / |l_i|, 1e-11 rad), the same length at the pin concerned: the oracle's root is converged to
1e-14 relative and the model stops its take-up at a clearance of 1e-11 mm, i.e. 1e-11 mm / |l|, two orders inside.
Self-check (a): 1e-12 mm (the same pieces measured twice, up to rounding of the turned pin centre; measured <=
1.5e-14 mm). Self-check (b): 5 % of g |l_i| on working pieces, SPEC section 5's table being first order on the
nominal contact normal (measured 1.1 % on the topological design, 3.1 % on the mixed one, whose 1e-3 rad rotation
moves the nearest point off that normal; on relief pins the nearest point slides and only the sense is asserted,
measured 0.002 to 2.1 times -g l_i).

The old approximation (the whole disc turned by the pitch error of the tooth the pin faces) gives exactly the
per-tooth gap of every pin whose nearest point lies on the tooth it faces: on these designs that is every flank
pin except some within a fraction of a degree of a root.  There the foot on the root segment can be covered by
the neighbour's half (turned over the root axis), whose line is tilted by the difference of the two errors.
test_per_tooth_differs_from_whole_disc_turn scans one such position per tooth and asserts a difference above
1e-6 mm at the largest, so the file fails against the old approximation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from topomod.model.params import Modification, Relief

TWO_PI = 2.0 * math.pi
LENGTH = 1e-9  # mm, gaps and clearances (module docstring)
ANGLE_FLOOR = 1e-11  # rad
SELF = 1e-12  # mm, oracle self-consistency
SMALL_SIGMA = 1.5e-5  # rad, ~3 arcsec
LARGE_SIGMA = 2e-4  # rad


def mixed_design():
    """A design exercising every piece: continuous relief, equidistant, shift, rotation (as in test_exact.py)."""
    rel = Relief(working_segment=(0.4, 2.3), root_clearance=0.03, tip_clearance=0.05, exponent=6.0, fit="continuous")
    return Modification(rotation=1e-3, equidistant=0.004, shift=-0.003, relief=rel)


def design(name, seed):
    return {"topological": seed.topological, "mixed": mixed_design()}[name]


class ToothPitchOracle:
    """The disc with each tooth turned by its own angle, from conftest's nominal closed profile (module docstring)."""

    spread = 1  # teeth searched on each side of the facing one

    def __init__(self, base):
        self.o = base
        self.zc, self.zp = base.zc, base.zp
        self._teeth = {}
        self.root_split = []  # split fraction of every root segment met (0.5 by symmetry)

    # -- tooth decomposition ------------------------------------------------------------
    def column(self, m):
        """Column of tooth_rotation for the tooth whose profile parameter starts at 2 pi m."""
        return m % self.zc

    def facing(self, i, phase):
        """m of the tooth pin i faces: its nominal contact parameter t_i lies in [2 pi m, 2 pi (m + 1))."""
        return math.floor((-TWO_PI * i * self.zc / self.zp + phase) / TWO_PI)

    def tooth(self, m):
        """Nominal elements of tooth m: ('piece', piece), ('segment', (a, b)), ('root-half', (axis end, end))."""
        if m in self._teeth:
            return self._teeth[m]
        o = self.o
        origin = TWO_PI * m
        pad = 0.05
        pieces, segs = o.closed_pieces(origin - pad, origin + TWO_PI + pad)
        own = [p for p in pieces if abs(p[4] - origin) < 1e-9]
        assert all(origin - 1e-9 <= p[0] < p[1] <= origin + TWO_PI + 1e-9 for p in own)
        assert all(p[1] - p[0] <= pad + 1e-12 for p in pieces if abs(p[4] - origin) >= 1e-9)  # neighbours' clips
        right = [p for p in own if p[2] > 0]
        left = [p for p in own if p[2] < 0]
        assert len(right) + len(left) == len(own) and right and left
        # each root of this tooth, with the piece of this tooth that ends there (to tell its side of the axis)
        roots = ((origin, min(right, key=lambda p: p[0])), (origin + TWO_PI, max(left, key=lambda p: p[1])))
        elements = [("piece", p) for p in own]
        for pa, pb in segs:
            pa, pb = np.asarray(pa, float), np.asarray(pb, float)
            for tau, piece in roots:
                ux, uy = o.theoretical(tau)
                fa, fb = ux * pa[1] - uy * pa[0], ux * pb[1] - uy * pb[0]
                if ux * pa[0] + uy * pa[1] > 0 and fa * fb < 0:  # crosses this root's axis: a root segment
                    mx, my = o.point(0.5 * (piece[0] + piece[1]), *piece[2:])
                    inside = ux * my - uy * mx
                    s = fa / (fa - fb)
                    self.root_split.append(s)
                    cross = pa + s * (pb - pa)
                    elements.append(("root-half", (cross, pa if fa * inside > 0 else pb)))
                    break
            else:
                elements.append(("segment", (pa, pb)))
        self._teeth[m] = elements
        return elements

    # -- distance ----------------------------------------------------------------------
    def tooth_distance(self, m, qx, qy):
        """(distance, where) from a point of tooth m's own (unturned) frame to nominal tooth m."""
        best, where = math.inf, None
        for kind, data in self.tooth(m):
            if kind == "piece":
                d, t = self.o._piece_distance(data, qx, qy)
                this = (kind, data[2], data[3], t)
            else:
                pa, pb = data
                e = pb - pa
                s_raw = ((qx - pa[0]) * e[0] + (qy - pa[1]) * e[1]) / (e @ e)
                s = min(max(s_raw, 0.0), 1.0)
                d = math.hypot(pa[0] + s * e[0] - qx, pa[1] + s * e[1] - qy)
                this = (kind, s_raw)
            if d < best:
                best, where = d, this
        return best, where

    def distance(self, i, beta, phase, gamma, spread=None):
        """(distance, (m, where)) from pin i's centre to the turned teeth, disc turned by beta (closing sense)."""
        o = self.o
        spread = self.spread if spread is None else spread
        sense = o.flank(i, phase) or 1
        cx, cy = o.pin_centre(i, phase)
        m0 = self.facing(i, phase)
        best, where = math.inf, None
        for m in range(m0 - spread, m0 + spread + 1):
            qx, qy = o.to_disc(cx, cy, o.ratio * phase + sense * beta + float(gamma[self.column(m)]))
            d, w = self.tooth_distance(m, qx, qy)
            if d < best:
                best, where = d, (m, w)
        return best, where

    def gap(self, i, beta, phase, gamma, spread=None):
        return self.distance(i, beta, phase, gamma, spread)[0] - self.o.rrp

    @staticmethod
    def at_axis_end(where):
        """True if the nearest point is the axis end of a root half (the open sliver; should not happen)."""
        return where[1][0] == "root-half" and where[1][1] <= 0.0

    def closing_angle(self, i, phase, gamma):
        """Root of gap_i(beta) = 0 by Brent's method, bracketed around g0/l (Oracle.closing_root) [rad]."""
        return self.o.closing_root(lambda b: self.gap(i, b, phase, gamma), self.o.arm(i, phase), f"pin {i}")

    def whole_disc_gap(self, i, beta, phase, gamma):
        """The old approximation: the whole nominal disc turned by the error of the tooth pin i faces."""
        sense = self.o.flank(i, phase) or 1
        return self.o.gap(i, beta + sense * float(gamma[self.column(self.facing(i, phase))]), phase)


@pytest.fixture(scope="module")
def pitch_oracle(seed, oracle_for):
    """pitch_oracle(name) -> ToothPitchOracle of design ``name`` ('topological', 'mixed'), cached."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = ToothPitchOracle(oracle_for(seed.gear, design(name, seed)))
        return cache[name]

    return get


def flank_pins(oracle, phase):
    return [i for i in range(oracle.zp) if oracle.o.flank(i, phase) != 0]


# ------------------------------------------------------------------------------------------------
# oracle self-checks (no model)
# ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, phase", [("topological", 0.05), ("mixed", 0.146)])
def test_oracle_uniform_rotation_is_a_turned_disc(name, phase, pitch_oracle):
    """All teeth turned by g = the nominal disc turned by g: gap_i(beta; g) = gap_i(beta + sense_i g; 0).

    Every flank pin, (g, beta) = (2e-5, 1e-4) and (-2e-4, 0) rad; 1e-12 mm.  A wrong sign of g would be off by
    2 g l_i (> 1 um at the working pins).  Also: every root segment splits at its midpoint (mirror ends; 1e-9),
    and searching five teeth instead of three changes nothing (pins 0, 5 and 39).
    """
    p = pitch_oracle(name)
    o = p.o
    pins = flank_pins(p, phase)
    worst = 0.0
    for g, beta in ((2e-5, 1e-4), (-2e-4, 0.0)):
        gamma = np.full(p.zc, g)
        for i in pins:
            sense = o.flank(i, phase)
            mine = p.gap(i, beta, phase, gamma)
            diff = mine - o.gap(i, beta + sense * g, phase)
            worst = max(worst, abs(diff))
            assert abs(diff) < SELF, (name, phase, g, beta, i, diff)
            if abs(o.arm(i, phase)) > 20:  # the wrong sign of g is far off there: the check discriminates
                assert abs(mine - o.gap(i, beta - sense * g, phase)) > 1.5 * abs(g) * 20, (name, i)
    print(f"\nuniform rotation, {name} psi={phase}: largest |difference| {worst:.2e} mm")
    assert p.root_split and max(abs(s - 0.5) for s in p.root_split) < 1e-9
    gamma = np.random.default_rng(5).normal(0.0, LARGE_SIGMA, p.zc)
    for i in (0, 5, 39):
        if o.flank(i, phase):
            assert p.gap(i, 0.0, phase, gamma, spread=2) == p.gap(i, 0.0, phase, gamma, spread=1)


@pytest.mark.parametrize("name, phase", [("topological", 0.037), ("mixed", 0.146)])
def test_oracle_single_tooth_moves_only_its_pins(name, phase, pitch_oracle):
    """One tooth turned by g = 2e-5 rad moves only the pins whose nearest point lies on it, in the sense of SPEC 5.

    Teeth faced by a working right-flank pin, a working left-flank pin and the pin nearest the root.  The moved
    pins are those the nominal oracle finds nearest to that tooth (at least one per tooth); every other flank
    pin's gap is unchanged to the last bit.  A moved pin whose nearest point is on a working piece changes by SPEC
    section 5's -g l_i within 5 % of g |l_i| (measured: 1.1 % topological, 3.1 % on the mixed design, whose 1e-3
    rad rotation moves the nearest point off the nominal contact normal); every moved pin changes in the sense of
    -g l_i (the relief pins by 0.002 to 2.1 times it: their nearest point slides along the relief).
    """
    p = pitch_oracle(name)
    o = p.o
    pins = flank_pins(p, phase)
    zero = np.zeros(p.zc)
    nominal = {i: p.distance(i, 0.0, phase, zero) for i in pins}
    g = 2e-5
    root_pin = max(pins, key=lambda i: math.cos(2 * math.pi * i / p.zp + phase))
    worked = 0
    for pick in (5, 34, root_pin):
        col = p.column(p.facing(pick, phase))
        gamma = zero.copy()
        gamma[col] = g
        moved = 0
        for i in pins:
            d0, (m, where) = nominal[i]
            change = p.gap(i, 0.0, phase, gamma) - (d0 - o.rrp)
            if p.column(m) != col:
                assert change == 0.0, (name, pick, i, change)
                continue
            moved += 1
            phi = 2 * math.pi * i / p.zp + phase
            first = -g * o.arm(i, phase) * math.copysign(1.0, math.sin(phi))  # SPEC section 5: -g l_i
            assert change * first > 0, (name, pick, i, change, first)
            if where[0] == "piece" and where[2] == "work":
                worked += 1
                assert abs(change - first) <= 0.05 * abs(first), (name, pick, i, change, first)
        assert moved >= 1, (name, pick)
    assert worked >= 2, name


# ------------------------------------------------------------------------------------------------
# both engines against the oracle
# ------------------------------------------------------------------------------------------------
def engines():
    from topomod.model.exact import exact_clearance as reference
    from topomod.model.exact_kernel import exact_clearance as compiled

    return {"reference": reference, "kernel": compiled}


def check_engines(p, gear, mod, phase, gamma, label, extra=None, sliver_allowed=False):
    """Every flank pin of both engines against the oracle ``p``: g0, theta per flank, Delta_i, a few beta_i.

    ``extra``: further per-tooth arguments of the engines (test_tooth_profile_oracle.py).  A pin whose nearest
    point (at beta = 0, or at the engine's theta for Delta_i) is a root half's axis end, the open sliver, fails
    the check, or with ``sliver_allowed`` is left out of it and reported.  Returns the largest differences seen
    (mm for lengths, rad for theta, mm for beta * |l|, and there) and the pins left out.
    """
    o = p.o
    pins = flank_pins(p, phase)
    g0, arm, sliver = {}, {}, set()
    for i in pins:
        d, where = p.distance(i, 0.0, phase, gamma)
        if p.at_axis_end(where):
            assert sliver_allowed, f"{label}: pin {i}'s nearest point is a root half's axis end: {where}"
            sliver.add(i)
        g0[i] = d - o.rrp
        arm[i] = abs(o.arm(i, phase))
    roots = {}

    def root(i):
        if i not in roots:
            roots[i] = p.closing_angle(i, phase, gamma)
        return roots[i]

    def angle_tol(i):
        return max(LENGTH / arm[i], ANGLE_FLOOR)

    worst = dict(gap=0.0, clearance=0.0, theta=0.0, beta=0.0, sliver=0.0)
    left_out = set(sliver)
    for engine, fn in engines().items():
        c = fn(gear, mod, phase, tooth_rotation=gamma, **(extra or {}))
        assert bool(np.all(c.converged)), (label, engine)
        for i in range(p.zp):
            f = o.flank(i, phase)
            assert c.flank[i] == f, (label, engine, i)
            if f == 0:
                assert np.isnan(c.gap[i]) and np.isnan(c.clearance[i]), (label, engine, i)
                continue
            diff = c.gap[i] - g0[i]
            if i in sliver:  # reported, not asserted
                worst["sliver"] = max(worst["sliver"], abs(diff))
                continue
            worst["gap"] = max(worst["gap"], abs(diff))
            assert abs(diff) < LENGTH, (label, engine, "g0", i, float(c.gap[i]), g0[i])
        for col, sense in ((0, 1), (1, -1)):
            side = [i for i in pins if o.flank(i, phase) == sense]
            theta = float(c.free_angle[col])
            at_theta = {}
            for i in side:
                d, where = p.distance(i, theta, phase, gamma)
                at_theta[i] = d - o.rrp
                diff = c.clearance[i] - at_theta[i]
                if p.at_axis_end(where):
                    assert sliver_allowed, f"{label}: pin {i} at theta: nearest point a root half's axis end"
                    left_out.add(i)
                    worst["sliver"] = max(worst["sliver"], abs(diff))
                    continue
                worst["clearance"] = max(worst["clearance"], abs(diff))
                assert abs(diff) < LENGTH, (label, engine, "Delta", i, float(c.clearance[i]), at_theta[i])
            # no pin of the flank has closed before theta (gap_i decreases with beta) ...
            assert min(at_theta.values()) > -LENGTH, (label, engine, sense)
            # ... and theta is the smallest root: among the 3 smallest g0/l and the pin left with the least gap
            ranked = [i for i in sorted(side, key=lambda i: g0[i] / arm[i]) if i not in sliver]
            candidates = set(ranked[:3]) | {min(side, key=at_theta.get)}
            contact = min(candidates, key=root)
            diff = theta - root(contact)
            worst["theta"] = max(worst["theta"], abs(diff))
            assert abs(diff) <= angle_tol(contact), (label, engine, "theta", sense, contact, theta, root(contact))
            # closing angles: the candidates and the flank pin nearest 20 deg from the root (a root-relief pin)
            phi = {i: (TWO_PI * i / p.zp + phase) % TWO_PI for i in side}
            relief_pin = min(side, key=lambda i: abs(math.radians(20.0) - min(phi[i], TWO_PI - phi[i])))
            for i in sorted(candidates | {relief_pin}):
                diff = c.closing_angle[i] - root(i)
                worst["beta"] = max(worst["beta"], abs(diff) * arm[i])
                assert abs(diff) <= angle_tol(i), (label, engine, "beta", i, float(c.closing_angle[i]), root(i))
    print(f"\n{label}: largest |model - oracle|: g0 {worst['gap']:.1e} mm, Delta {worst['clearance']:.1e} mm, "
          f"theta {worst['theta']:.1e} rad, beta*|l| {worst['beta']:.1e} mm; left out (axis end): {sorted(left_out)}, "
          f"|model - oracle| there {worst['sliver']:.1e} mm")
    return worst, left_out


CASES = [  # design, crank phase, sigma of the pitch errors, numpy seed
    ("topological", 0.0, SMALL_SIGMA, 101),
    ("topological", 0.083, SMALL_SIGMA, 102),
    ("mixed", 0.037, SMALL_SIGMA, 103),
    ("mixed", 0.121, SMALL_SIGMA, 104),
    ("topological", 0.05, LARGE_SIGMA, 105),
]


@pytest.mark.parametrize("name, phase, sigma, rng_seed", CASES)
def test_engines_match_per_tooth_oracle(name, phase, sigma, rng_seed, seed, pitch_oracle):
    """Both engines with random tooth pitch errors (normal, sigma 1.5e-5 rad ~ 3 arcsec, and 2e-4 rad) against
    the oracle: g0 of every flank pin and Delta_i at the engine's theta within 1e-9 mm; theta of each flank the
    smallest oracle root of that flank and a few closing angles within 1e-9 mm / arm (1e-11 rad floor).  The mixed
    design with the large errors is checked at the discriminating phase of test_per_tooth_differs_from_whole_disc_turn.
    """
    gamma = np.random.default_rng(rng_seed).normal(0.0, sigma, 39)
    check_engines(pitch_oracle(name), seed.gear, design(name, seed), phase, gamma,
                  f"{name} psi={phase} sigma={sigma:g}")


def test_per_tooth_differs_from_whole_disc_turn(seed, pitch_oracle):
    """The change is visible: a pin whose gap differs by > 1e-6 mm from the whole disc turned by its tooth's error.

    Mixed design (root segments 0.21 mm long), pitch errors sigma 2e-4 rad (seed 106).  The pin 0.41 deg before a
    root (psi = 0.15 + 2 pi n / z_p puts pin 39 - n there, in front of a different tooth for each n = 0 .. 38) has
    its foot on the root segment a few um from the axis; where the neighbour's half is turned over that foot, the
    nearest point lies on the neighbour and its line is tilted by the difference of the two errors.  Of the phases
    whose nearest point is on the neighbouring tooth and not at a root half's axis end (the open sliver), the one
    with the largest difference is taken: it must exceed 1e-6 mm (measured 1.2e-5 mm, pin 8 at n = 31), and both
    engines are then checked against the oracle at that phase as in test_engines_match_per_tooth_oracle.  On the
    way, the root pin's g0 from both engines (one batched call over the 39 phases) must equal the oracle within
    1e-9 mm at every phase whose nearest point is not a root half's axis end (8 of the 39 are, and are left out).
    """
    p = pitch_oracle("mixed")
    mod = mixed_design()
    gamma = np.random.default_rng(106).normal(0.0, LARGE_SIGMA, 39)
    phases = 0.15 + 2 * math.pi * np.arange(p.zc) / p.zp
    batch = {engine: fn(seed.gear, mod, phases, tooth_rotation=gamma) for engine, fn in engines().items()}
    found, worst, sliver = [], 0.0, 0
    for n, phase in enumerate(phases):
        i = (p.zp - 1 - n) % p.zp
        assert p.o.flank(i, phase) == -1
        d, where = p.distance(i, 0.0, phase, gamma)
        if p.at_axis_end(where):  # foot in the open sliver: left out (see the module docstring)
            sliver += 1
            continue
        for engine, c in batch.items():  # the root pin at every such phase, batched
            worst = max(worst, abs(c.gap[n, i] - (d - p.o.rrp)))
            assert abs(c.gap[n, i] - (d - p.o.rrp)) < LENGTH, (engine, n, i, float(c.gap[n, i]), d - p.o.rrp)
        if where[0] != p.facing(i, phase):
            found.append((abs(d - p.o.rrp - p.whole_disc_gap(i, 0.0, phase, gamma)), n, i, float(phase)))
    diff, n, i, phase = max(found)
    print(f"\nroot pin over {p.zc} teeth: largest |model - oracle| {worst:.1e} mm ({sliver} in the sliver, left out); "
          f"per-tooth vs whole-disc turn: pin {i} at n = {n} (psi = {phase:.6f}): {diff:.3e} mm")
    assert diff > 1e-6, (n, i, diff)
    check_engines(p, seed.gear, mod, phase, gamma, f"mixed psi={phase:.6f} sigma={LARGE_SIGMA:g}")


def test_tooth_rotation_broadcasts_over_a_batch(seed):
    """``tooth_rotation`` broadcasts to batch + (z_c,): a batch of two phases with one row of errors each, and one
    row (z_c,) shared by both, give what the scalar calls give (those are checked against the oracle above).

    Tolerance 1e-9 mm and 1e-9 mm / r'_c: a batched take-up may iterate further than a scalar one, moving results
    by up to its 1e-11 mm stopping tolerance.
    """
    phases = np.array([0.0, 0.083])
    rows = np.stack([np.random.default_rng(s).normal(0.0, SMALL_SIGMA, 39) for s in (101, 102)])
    for engine, fn in engines().items():
        for gamma in (rows, rows[0]):
            batch = fn(seed.gear, seed.topological, phases, tooth_rotation=gamma)
            for k, phase in enumerate(phases):
                row = gamma[k] if gamma.ndim == 2 else gamma
                one = fn(seed.gear, seed.topological, float(phase), tooth_rotation=row)
                for field in ("gap", "clearance"):
                    np.testing.assert_allclose(getattr(batch, field)[k], getattr(one, field), rtol=0, atol=LENGTH,
                                               err_msg=f"{engine} {field} {k} {gamma.shape}")
                np.testing.assert_allclose(batch.free_angle[k], one.free_angle, rtol=0, atol=LENGTH / 85.8,
                                           err_msg=f"{engine} theta {k} {gamma.shape}")
