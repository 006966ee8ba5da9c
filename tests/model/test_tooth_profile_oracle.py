"""Per-tooth profile deviations in the exact clearance (``tooth_equidistant``, ``tooth_flank_rotation``) against an
independent oracle.

Contract checked.  ``topomod.model.exact.exact_clearance`` (numpy reference) and
``topomod.model.exact_kernel.exact_clearance`` (compiled kernel) take ``tooth_equidistant`` [mm] and
``tooth_flank_rotation`` [rad], default 0, broadcast to ``batch + (z_c,)`` (column k-1 = tooth k, SPEC section 0
numbering).  Tooth k is the tooth of the closed modified profile (SPEC section 2) of the design whose modification
is the nominal one with equidistant + tooth_equidistant[k-1] (+ removes material) and per-flank rotation +
tooth_flank_rotation[k-1] (both flanks, the usual sign per flank: the tooth stays symmetric about its tip axis),
cut out as the pitch oracle cuts a tooth (its flanks, relief steps, tip junction, its half of each root segment up
to its own root axis; an overlapping root keeps each flank cut at the axis), then turned by tooth_rotation[k-1]
as before.  gap_i(beta) is the distance from pin i's centre to the union of the teeth minus the pin radius.
Where two neighbouring teeth differ, their root halves end at different points of the root axis: that step is
left open by definition.

The oracle (:class:`ToothProfileOracle`) shares with the model only the SPEC text, conftest's :class:`Oracle`
(written from SPEC section 2 alone) and :class:`ToothPitchOracle` of test_tooth_pitch_oracle.py (loaded by file
path, not edited), which is itself built on nothing but that Oracle.  It was written without reading model/exact.py,
exact_kernel.py, trace_kernel.py or deviations.py (only the signature line and docstring head of
``exact_clearance``).  For tooth k it builds a plain ``Oracle(gear, modification_k)`` of the disc of identical
teeth with tooth k's deltas (``dataclasses.replace`` of the nominal Modification; cached per pair of deltas) and
lets that design's ToothPitchOracle cut and measure tooth k; pin centres, flanks, force arms and the pin radius
come from the nominal Oracle (they do not depend on the modification); ToothPitchOracle's ``distance`` then
takes the minimum over the facing tooth and its two neighbours, each turned by its pitch error.  From the model it
reads only plain numbers of the parameter dataclasses and, in the comparisons, the engines' outputs.  A pin whose
nearest point is the axis end of a root half (``ToothPitchOracle.at_axis_end``: the open step) is reported and
left out of the assertions; the engines' difference from the oracle there is printed (measured 1.5e-14 to
4.4e-14 mm, so the engines treat the step as open too).

Self-checks that need no model (test_oracle_*): (a) all teeth with the same delta (equidistant 1.5e-3 mm on the
topological design, flank rotation -3e-5 rad on the mixed one) equal a plain conftest Oracle of the nominal design
with that delta added, every flank pin at beta = 0 and 1e-4 rad (measured <= 1e-14 mm); on working pins the
delta moves the gap by d_e or d_d |l_i| (5 %), so a delta left out or of the wrong sign would show; every root
segment still splits at its midpoint.  (b) one tooth with material removed (5e-3 mm size, or 5e-5 rad flank
rotation) changes exactly the pins whose nearest point is on it, each gap grows, the others are unchanged to the
last bit; on working pieces by exactly d_e (1e-12 mm: the equidistant is the offset of the same rotated theoretical
flank) or by d_d |l_i| within 5 % (measured 0.09 % to 0.13 %).

Engine checks: (1) test_engines_match_per_tooth_profile_oracle, both engines, seed topological design at psi = 0,
0.083 and 0.05 and the mixed design at 0.037 and 0.121, random per-tooth deltas (numpy seeds 201-205; equidistant
normal sigma 1e-3 mm, flank rotation sigma 1e-5 rad; at 0.121 and 0.05 also pitch errors sigma 1.5e-5 rad): g0 of
every flank pin (NaN for pins of neither flank), Delta_i = the oracle's gap at each engine's own theta, theta of
each flank = the smallest oracle closing angle (no flank pin's oracle gap at theta below -1e-9 mm, and theta equal
to the smallest Brent root among the three pins of smallest g0/|l| and the pin left with the least gap), the
closing angles of those pins and of a root-relief pin (~20 deg) per flank.  (2)
test_engines_change_exactly_the_pins_of_the_changed_tooth: one tooth (faced by pin 5, pin 34, the root pin) changed
by 5e-3 mm in size or 5e-5 rad in flank rotation: the set of pins whose engine gap moves by > 1e-6 mm must be the set
the oracle finds on that tooth, and every pin's change must equal the oracle's within 1e-9 mm.  It fails (checked by
mutating the call) if the arguments are ignored, rolled by one tooth, the numbering reversed, the flank rotation's
sign flipped, or the flank rotation applied as a rigid turn of the tooth.  (3) broadcasting over a batch of phases.

Measured (at 7f52a2f, both engines): g0 and Delta_i <= 1.9e-12 mm, theta <= 8.2e-14 rad, closing angles
<= 4.6e-12 mm / |l_i|; one-tooth changes <= 1.6e-13 mm.  Left out as axis-end pins: pin 39 of the mixed design at
psi = 0.121 (random case), and pins 0 and 39 there when tooth 1 is shrunk by 5e-3 mm (the shrunk tooth's root half
recedes and the neighbour's protrudes by the size error, so the root pins' nearest point is its axis end).

Tolerances (as the pitch file).  Gaps and clearances: 1e-9 mm, as test_exact.py: the oracle resolves the distance
to ~2e-12 mm (dense sampling refined to 1e-13 rad), and 1e-9 mm is 1e-3 of the 1 um scale of the clearances and
30x below the smallest margin of the seed study (SPEC V6).  Angles: max(1e-9 mm / |l_i|, 1e-11 rad), the same
length at the pin concerned: the oracle's root is converged to 1e-14 relative and the model stops its take-up at a
clearance of 1e-11 mm, i.e. 1e-11 mm / |l|, two orders inside.  Self-check (a): 1e-12 mm (the same pieces
measured twice, up to rounding).  Self-check (b): exact zero off the tooth (the oracle's minimum over teeth whose
nearest one did not change), 1e-12 mm for the size error on working pieces (exact offset), 5 % of d_d |l_i| for the
flank rotation (SPEC section 2's table is first order on the nominal contact normal).  "Moved" in (2): 1e-6 mm, far
between 1e-9 mm and the smallest expected change (a few 1e-5 mm at a root pin, 0.5 um for d_d |l| at a working
pin).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest


def _load_pitch_module():
    """tests/model/test_tooth_pitch_oracle.py by file path (the suite runs with --import-mode=importlib)."""
    name = "topomod_tests_tooth_pitch_oracle"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).resolve().with_name(
            "test_tooth_pitch_oracle.py"))
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


_pitch = _load_pitch_module()
ToothPitchOracle = _pitch.ToothPitchOracle
mixed_design = _pitch.mixed_design

TWO_PI = 2.0 * math.pi
LENGTH = 1e-9  # mm, gaps and clearances (module docstring)
ANGLE_FLOOR = 1e-11  # rad
SELF = 1e-12  # mm, oracle self-consistency
SIZE_SIGMA = 1e-3  # mm, per-tooth equidistant (size) errors
FLANK_SIGMA = 1e-5  # rad, per-tooth flank-rotation errors
PITCH_SIGMA = 1.5e-5  # rad, per-tooth pitch errors (~3 arcsec), the combined case


def design(name, seed):
    return {"topological": seed.topological, "mixed": mixed_design()}[name]


class ToothProfileOracle(ToothPitchOracle):
    """The disc whose tooth k is the tooth of the design with its own equidistant and flank-rotation deltas.

    Tooth m (column ``m mod z_c``) is cut, exactly as :class:`ToothPitchOracle` cuts it, out of the closed profile
    of conftest's :class:`Oracle` built for the nominal modification with ``equidistant + d_e[col]`` and
    ``rotation + d_d[col]`` (a disc of identical teeth of that design).  Pin positions, flanks, arms and the pin
    radius come from the nominal oracle (they do not depend on the modification).  ``distance``, ``gap``,
    ``closing_angle`` and ``at_axis_end`` are :class:`ToothPitchOracle`'s, so ``tooth_rotation`` then turns each
    of these teeth as before.
    """

    def __init__(self, oracle_cls, gear, mod, equidistant=0.0, flank_rotation=0.0):
        super().__init__(oracle_cls(gear, mod))
        self.gear, self.mod, self.oracle_cls = gear, mod, oracle_cls
        d_e = np.broadcast_to(np.asarray(equidistant, float), (self.zc,))
        d_d = np.broadcast_to(np.asarray(flank_rotation, float), (self.zc,))
        self.keys = [(float(d_e[c]), float(d_d[c])) for c in range(self.zc)]
        self._designs = {}

    def design_of(self, col) -> ToothPitchOracle:
        """ToothPitchOracle of the disc of identical teeth shaped like tooth ``col + 1`` (cached per delta pair)."""
        key = self.keys[col]
        if key not in self._designs:
            d_e, d_d = key
            mod = dataclasses.replace(self.mod, equidistant=float(self.mod.equidistant) + d_e,
                                      rotation=float(self.mod.rotation) + d_d)
            self._designs[key] = ToothPitchOracle(self.oracle_cls(self.gear, mod))
        return self._designs[key]

    def tooth(self, m):
        return self.design_of(self.column(m)).tooth(m)

    def tooth_distance(self, m, qx, qy):
        return self.design_of(self.column(m)).tooth_distance(m, qx, qy)

    @property
    def root_splits(self):
        return [s for d in self._designs.values() for s in d.root_split]


flank_pins = _pitch.flank_pins


def nearest_kind(where):
    """('piece', branch) / ('segment',) / ('root-half',) of a ToothPitchOracle ``where``."""
    w = where[1]
    return (w[0], w[2]) if w[0] == "piece" else (w[0],)


# ------------------------------------------------------------------------------------------------
# oracle self-checks (no model)
# ------------------------------------------------------------------------------------------------
UNIFORM = [  # design, phase, which delta, value
    ("topological", 0.05, "equidistant", 1.5e-3),
    ("mixed", 0.146, "flank_rotation", -3e-5),
]


@pytest.mark.parametrize("name, phase, kind, value", UNIFORM)
def test_oracle_uniform_delta_is_the_shifted_design(name, phase, kind, value, seed, oracle_for):
    """All teeth with the same delta = the nominal design with that delta added, via a plain conftest Oracle.

    Every flank pin at beta = 0 and 1e-4 rad (closing sense), 1e-12 mm (the same pieces measured twice: once cut
    into teeth, once as one closed profile).  The check discriminates: on working pins the delta moves the gap by
    about d_e (or d_d |l_i|), which a wrong sign or a delta left out would miss.  Every root segment of every
    design met still splits at its midpoint (mirror ends, 1e-9).
    """
    mod = design(name, seed)
    deltas = {"equidistant": value, "flank_rotation": 0.0}
    if kind == "flank_rotation":
        deltas = {"equidistant": 0.0, "flank_rotation": value}
    p = ToothProfileOracle(oracle_for, seed.gear, mod, **deltas)
    shifted = oracle_for(seed.gear, dataclasses.replace(
        mod, equidistant=float(mod.equidistant) + deltas["equidistant"],
        rotation=float(mod.rotation) + deltas["flank_rotation"]))
    nominal = p.o
    zero = np.zeros(p.zc)
    worst, moved = 0.0, 0
    for i in flank_pins(p, phase):
        for beta in (0.0, 1e-4):
            mine = p.gap(i, beta, phase, zero)
            diff = mine - shifted.gap(i, beta, phase)
            worst = max(worst, abs(diff))
            assert abs(diff) < SELF, (name, kind, i, beta, diff)
        d0, where = p.distance(i, 0.0, phase, zero)
        if nearest_kind(where) == ("piece", "work"):
            first = value if kind == "equidistant" else value * abs(p.o.arm(i, phase))
            change = d0 - p.o.rrp - nominal.gap(i, 0.0, phase)
            assert abs(change - first) <= 0.05 * abs(first), (name, kind, i, change, first)
            moved += 1
    assert moved >= 10, (name, kind, moved)
    assert p.root_splits and max(abs(s - 0.5) for s in p.root_splits) < 1e-9
    print(f"\nuniform {kind} {value:g}, {name} psi={phase}: largest |difference| {worst:.2e} mm")


SINGLE = [  # design, phase, which delta, value (both remove material)
    ("mixed", 0.146, "equidistant", 5e-3),
    ("topological", 0.037, "flank_rotation", 5e-5),
]


@pytest.mark.parametrize("name, phase, kind, value", SINGLE)
def test_oracle_single_tooth_moves_only_its_pins(name, phase, kind, value, seed, oracle_for):
    """One tooth changed (material removed) moves only the pins whose nearest point lies on it.

    Teeth faced by a working right-flank pin (5), a working left-flank pin (34) and the pin nearest the root.  The
    moved pins are those the nominal oracle finds nearest to that tooth; every other flank pin's gap is unchanged
    to the last bit (removing material from one tooth cannot bring it nearer).  A moved pin on a working piece
    changes by d_e (equidistant: the offset curve of the same rotated theoretical flank) within 1e-12 mm, or by
    SPEC section 2's d_d |l_i| within 5 % (first order, on the nominal contact normal); every moved pin's gap grows.
    """
    mod = design(name, seed)
    nominal = ToothProfileOracle(oracle_for, seed.gear, mod)
    pins = flank_pins(nominal, phase)
    zero = np.zeros(nominal.zc)
    before = {i: nominal.distance(i, 0.0, phase, zero) for i in pins}
    root_pin = max(pins, key=lambda i: math.cos(TWO_PI * i / nominal.zp + phase))
    worked, spread = 0, []
    for pick in (5, 34, root_pin):
        col = nominal.column(nominal.facing(pick, phase))
        delta = np.zeros(nominal.zc)
        delta[col] = value
        kw = {"equidistant": delta} if kind == "equidistant" else {"flank_rotation": delta}
        p = ToothProfileOracle(oracle_for, seed.gear, mod, **kw)
        moved = 0
        for i in pins:
            d0, (m, where) = before[i]
            change = p.distance(i, 0.0, phase, zero)[0] - d0
            if p.column(m) != col:
                assert change == 0.0, (name, kind, pick, i, change)
                continue
            moved += 1
            assert change > 0, (name, kind, pick, i, change)
            if where[0] == "piece" and where[2] == "work":
                worked += 1
                if kind == "equidistant":
                    assert abs(change - value) < SELF, (name, pick, i, change)
                else:
                    first = value * abs(p.o.arm(i, phase))
                    spread.append(change / first - 1)
                    assert abs(change - first) <= 0.05 * first, (name, pick, i, change, first)
        assert moved >= 1, (name, kind, pick)
    assert worked >= 2, (name, kind)
    if spread:
        print(f"\nsingle tooth flank rotation, {name}: change / (d_d |l|) - 1 in "
              f"[{min(spread):.2e}, {max(spread):.2e}]")


# ------------------------------------------------------------------------------------------------
# both engines against the oracle
# ------------------------------------------------------------------------------------------------
engines = _pitch.engines


def run(fn, gear, mod, phase, d_e, d_d, gamma):
    return fn(gear, mod, phase, tooth_rotation=gamma, tooth_equidistant=d_e, tooth_flank_rotation=d_d)


def check_engines(p, gear, mod, phase, d_e, d_d, gamma, label):
    """Every flank pin of both engines against the oracle (the pitch file's check_engines with the per-tooth
    profile arguments): pins whose nearest point is a root half's axis end are left out and reported.  Returns
    the largest differences seen and the pins left out."""
    return _pitch.check_engines(p, gear, mod, phase, gamma, label,
                                extra=dict(tooth_equidistant=d_e, tooth_flank_rotation=d_d), sliver_allowed=True)


CASES = [  # design, crank phase, with pitch errors, numpy seed
    ("topological", 0.0, False, 201),
    ("topological", 0.083, False, 202),
    ("mixed", 0.037, False, 203),
    ("mixed", 0.121, True, 204),
    ("topological", 0.05, True, 205),
]


def random_deltas(rng_seed, zc, pitch):
    rng = np.random.default_rng(rng_seed)
    d_e = rng.normal(0.0, SIZE_SIGMA, zc)
    d_d = rng.normal(0.0, FLANK_SIGMA, zc)
    gamma = rng.normal(0.0, PITCH_SIGMA, zc) if pitch else np.zeros(zc)
    return d_e, d_d, gamma


@pytest.mark.parametrize("name, phase, pitch, rng_seed", CASES)
def test_engines_match_per_tooth_profile_oracle(name, phase, pitch, rng_seed, seed, oracle_for):
    """Both engines with random per-tooth size (sigma 1e-3 mm) and flank-rotation (sigma 1e-5 rad) errors, twice
    combined with pitch errors (sigma 1.5e-5 rad), against the oracle: g0 of every flank pin and Delta_i at the
    engine's theta within 1e-9 mm; theta of each flank the smallest oracle root of that flank and a few closing
    angles within 1e-9 mm / |l| (1e-11 rad floor); NaN for pins of neither flank.
    """
    mod = design(name, seed)
    d_e, d_d, gamma = random_deltas(rng_seed, seed.gear.teeth, pitch)
    p = ToothProfileOracle(oracle_for, seed.gear, mod, d_e, d_d)
    check_engines(p, seed.gear, mod, phase, d_e, d_d, gamma,
                  f"{name} psi={phase} {'with' if pitch else 'without'} pitch errors")


ONE_TOOTH = [  # design, crank phase, which argument, value (both remove material)
    ("topological", 0.0, "equidistant", 5e-3),
    ("mixed", 0.121, "equidistant", 5e-3),
    ("topological", 0.083, "flank_rotation", 5e-5),
    ("mixed", 0.037, "flank_rotation", 5e-5),
]


@pytest.mark.parametrize("name, phase, kind, value", ONE_TOOTH)
def test_engines_change_exactly_the_pins_of_the_changed_tooth(name, phase, kind, value, seed, oracle_for):
    """One tooth changed by 5e-3 mm in size (or 5e-5 rad in flank rotation): exactly the pins the oracle finds on it
    change, by the oracle's amount (1e-9 mm); every other pin is unchanged (1e-9 mm).

    Teeth faced by a working right-flank pin (5), a working left-flank pin (34) and the pin nearest the root.  A
    change of 5e-3 mm (or d_d |l| > 0.5 um) is far above 1e-9 mm: an argument ignored, applied to the wrong tooth
    (k instead of k - 1, the numbering reversed) or with the wrong sign fails here.  The oracle's "after" distance
    is recomputed for every pin whose searched teeth (facing one +-1) include the changed one; for the others it
    is the "before" distance bit for bit (the oracle does not look at the changed tooth).
    """
    mod = design(name, seed)
    zc = seed.gear.teeth
    zero = np.zeros(zc)
    nominal = ToothProfileOracle(oracle_for, seed.gear, mod)
    pins = flank_pins(nominal, phase)
    before = {i: nominal.distance(i, 0.0, phase, zero) for i in pins}
    root_pin = max(pins, key=lambda i: math.cos(TWO_PI * i / nominal.zp + phase))
    base = {engine: run(fn, seed.gear, mod, phase, zero, zero, zero) for engine, fn in engines().items()}
    worst, left_out, compared = 0.0, [], 0
    for pick in (5, 34, root_pin):
        col = nominal.column(nominal.facing(pick, phase))
        delta = zero.copy()
        delta[col] = value
        d_e, d_d = (delta, zero) if kind == "equidistant" else (zero, delta)
        p = ToothProfileOracle(oracle_for, seed.gear, mod, d_e, d_d)
        expected, on_it, sliver = {}, set(), {}
        for i in pins:
            m0 = p.facing(i, phase)
            d_before, where_before = before[i]
            if col in {p.column(m) for m in range(m0 - p.spread, m0 + p.spread + 1)}:
                d_after, where_after = p.distance(i, 0.0, phase, zero)
            else:
                d_after, where_after = d_before, where_before
            on_tooth = p.column(where_before[0]) == col
            if p.at_axis_end(where_before) or p.at_axis_end(where_after):
                sliver[i] = d_after - d_before
                continue
            expected[i] = d_after - d_before
            if on_tooth:
                on_it.add(i)
                assert expected[i] > 0, (name, kind, pick, i, expected[i])
            else:
                assert expected[i] == 0.0, (name, kind, pick, i, expected[i])
        # the picked pin's nearest point is on the changed tooth; it is compared unless the change leaves its
        # nearest point at a root half's axis end (the root pin of the mixed design at psi = 0.121: the shrunk
        # tooth's root half recedes and the neighbour's protrudes by the size error)
        assert p.column(before[pick][1][0]) == col and (pick in on_it or pick in sliver), (name, kind, pick)
        assert on_it or pick == root_pin, (name, kind, pick)
        for engine, fn in engines().items():
            c = run(fn, seed.gear, mod, phase, d_e, d_d, zero)
            change = c.gap - base[engine].gap
            moved = {i for i in expected if abs(change[i]) > 1e-6}
            assert moved == on_it, (name, kind, engine, "tooth", col + 1, sorted(moved), sorted(on_it))
            for i, want in expected.items():
                worst = max(worst, abs(change[i] - want))
                assert abs(change[i] - want) < LENGTH, (name, kind, engine, col + 1, i, float(change[i]), want)
            for i, want in sliver.items():  # reported, not asserted
                left_out.append((col + 1, i, engine, float(abs(change[i] - want))))
        compared += len(on_it)
    print(f"\none tooth {kind} {value:g}, {name} psi={phase}: {compared} changed pins compared, largest "
          f"|model change - oracle change| {worst:.1e} mm; left out (tooth, pin, engine, |model - oracle| there): "
          f"{left_out}")


def test_per_tooth_arguments_broadcast_over_a_batch(seed):
    """``tooth_equidistant`` and ``tooth_flank_rotation`` broadcast to batch + (z_c,): a batch of two phases with one
    row each, and one row (z_c,) shared by both, give what the scalar calls give (those are checked against the
    oracle above).  Tolerance 1e-9 mm and 1e-9 mm / r'_c, as the pitch file: a batched take-up may iterate further
    than a scalar one, moving results by up to its 1e-11 mm stopping tolerance.
    """
    phases = np.array([0.0, 0.083])
    zc = seed.gear.teeth
    rows = [random_deltas(s, zc, False)[:2] for s in (201, 202)]
    d_e, d_d = np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows])
    for engine, fn in engines().items():
        for e, d in ((d_e, d_d), (d_e[0], d_d[0]), (d_e, d_d[0])):
            batch = run(fn, seed.gear, seed.topological, phases, e, d, 0.0)
            for k, phase in enumerate(phases):
                one = run(fn, seed.gear, seed.topological, float(phase), e[k] if e.ndim == 2 else e,
                          d[k] if d.ndim == 2 else d, 0.0)
                for field in ("gap", "clearance"):
                    np.testing.assert_allclose(getattr(batch, field)[k], getattr(one, field), rtol=0, atol=LENGTH,
                                               err_msg=f"{engine} {field} {k} {e.shape} {d.shape}")
                np.testing.assert_allclose(batch.free_angle[k], one.free_angle, rtol=0, atol=LENGTH / 85.8,
                                           err_msg=f"{engine} theta {k} {e.shape} {d.shape}")
