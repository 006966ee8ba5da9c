"""Golden tests of study/report/text.py: the command line's text summaries of small hand-made result records.

The records below are written by hand (no Monte Carlo run, no fit): each key the format functions read, with
values chosen to reach every branch (interference, a null output, a rounded QMC count, the as-ground line, the
Sobol table, a binding requirement of each kind, a fixed and an uninformed parameter).  The golden file
tests/reference/text_summaries.txt holds their text; it is regenerated only on purpose, after reading the diff::

    TOPOMOD_UPDATE_GOLDEN=1 .venv/bin/python -m pytest tests/study/report/test_text.py -k golden

The text the CLI printed before these functions existed (study/cli.py at 164681f) was compared with theirs on the
seed study (evaluate, tolerance --samples 512, fit --steps 50, allocate): the same bytes.
"""

from __future__ import annotations

import difflib
import os
from pathlib import Path

import pytest

from topomod.study.report import text

GOLDEN = Path(__file__).resolve().parents[2] / "reference" / "text_summaries.txt"

EVALUATE = {
    "study": "seed", "clearance_model": "exact", "hertz": "corrected", "approach": "puttock-thwaite",
    "K1": 0.7685589519650655, "phase_deg": 4.5, "free_angle_per_side_arcmin": 0.80128,
    "free_angle_left_arcmin": 0.80131,
    "dead_band_arcmin": 1.60259, "backlash_arcmin": 1.60259, "lost_motion_arcmin": 1.6071, "interference": False,
    "teeth_in_contact": 14, "first_pin": 3, "last_pin": 16, "max_contact_force_N": 337.4189,
    "max_pin_force_N": 336.6222, "max_deformation_um": 1.48142, "max_contact_stress_MPa": 701.63,
    "torsional_stiffness_Nm_per_arcmin": 7560.14, "band_stiffness_Nm_per_arcmin": None,
    "transmission_error_period_deg": 9.0, "transmission_error_phases": 16, "transmission_error_arcsec": 0.22703,
    "kinematic_transmission_error_arcsec": 0.00504, "kinematic_disc_torque_Nm": 2.3,
    "pins": [1, 2, 3], "pin_angles_deg": [9.0, 18.0, 27.0], "clearance_um": [11.35351, 4.01962, None],
    "contact_forces_N": [0.0, 0.0, 61.2031], "converged": True,
}
INTERFERING = EVALUATE | {
    "free_angle_per_side_arcmin": -0.0123, "free_angle_left_arcmin": None, "dead_band_arcmin": -0.0246,
    "backlash_arcmin": None, "lost_motion_arcmin": None, "interference": True, "contact_forces_N": None,
    "converged": False,
}
_SOBOL = {"total_order": 0.8617, "total_low": 0.3902, "total_high": 1.7851, "first_order": -1.1081,
          "first_low": -10.185, "first_high": 7.6512}
TOLERANCE = {
    "study": "seed", "samples": 512, "samples_requested": 512, "method": "mc", "phases": 8,
    "clearance_model": "consistent", "interval": "wilson 95%",
    "interference": {"p": 0.0, "interval": [0.0, 0.00745]},
    "requirements": {"backlash_arcmin": {"sense": "max", "limit": 2.8, "p": 0.052734, "interval": [0.03649, 0.075643]},
                     "teeth_in_contact": {"sense": "min", "limit": 5, "p": 0.021484, "interval": [0.01204, 0.03806],
                                          "torque_sense": "clockwise"}},
    "any_violation": {"p": 0.087891, "interval": [0.06633, 0.115594]},
    "as_ground": {"path": "reports/seed/fit/fit.json", "sha256": "0123456789abcdef" * 4, "status": "converged",
                  "posterior_rows": 4096, "group": "as-ground modification",
                  "parameters": {"rotation_rad": {"mean": 0.000232231, "sd": 4.1462e-07},
                                 "exponent_per_rad": {"mean": 6.94601, "sd": 0.015703}}},
    "outputs": {"backlash_arcmin": {"mean": 2.29512, "sd": 0.31502, "p01": 1.66503, "p50": 2.29201, "p99": 2.88344},
                "teeth_in_contact": {"mean": 6.3633, "sd": 0.97371, "p01": 4, "p50": 6, "p99": 8}},
    "sobol_samples": 16,
    "sobol": {"backlash_arcmin": {"profile_size": _SOBOL, "as-ground modification": _SOBOL | {"first_order": None}}},
}
QUASI = {k: v for k, v in TOLERANCE.items() if k not in ("sobol", "sobol_samples", "as_ground")} | {
    "method": "qmc", "samples": 1024, "samples_requested": 1000,
    "outputs": {"max_contact_force_N": {"mean": 2031.2, "sd": 706.51, "p01": None, "p50": 1914.3, "p99": 4033.0}},
}
REQUIREMENTS = {"backlash_arcmin": {"sense": "max", "limit": 2.8}, "teeth_in_contact": {"sense": "min", "limit": 5}}
ALLOCATION = {
    "optimiser": "nlopt LN_COBYLA", "evaluations": 150, "samples": 1024, "cost_before": 8.0, "cost_after": 7.3412,
    "feasible": True, "passed": True, "verify_samples": 4096,
    "tolerances": [{"name": "pin_radius", "stated": 1.0, "allocated": 1.64612, "unit": "um", "scale": 1.64612},
                   {"name": "pin_angular_position", "stated": 5.0, "allocated": 5.63401, "unit": "arcsec",
                    "scale": 1.126802}],
    "requirements": [{"output": "backlash_arcmin", "target": 0.05, "verified": 0.033936, "verified_upper95": 0.038911},
                     {"output": "teeth_in_contact", "target": 0.05, "verified": 0.036133,
                      "verified_upper95": 0.041245}],
    "binding": "teeth_in_contact", "binding_reason": "active at the optimum", "active": ["teeth_in_contact",
                                                                                        "backlash_arcmin"],
    "nominal": {"backlash_arcmin": 1.6026, "teeth_in_contact": 14.0}, "violated_at_nominal": [],
}
INFEASIBLE = ALLOCATION | {
    "feasible": False, "passed": False, "binding": "backlash_arcmin",
    "binding_reason": "violated at the nominal design",
    "nominal": {"backlash_arcmin": 3.04123, "teeth_in_contact": None},
    "violated_at_nominal": ["backlash_arcmin", "teeth_in_contact"],
}
UNBOUND = ALLOCATION | {"binding": None, "binding_reason": "no requirement is active at the optimum", "active": []}
FIT = {
    "study": "seed", "data": [{"path": "data/profile_seed.csv"}, {"path": "data/lost_motion_seed.csv"}],
    "diagnostics": {"status": "unreliable", "n_steps": 50, "n_walkers": 16, "acceptance": 0.4049,
                    "tau": [5.71, 3.2], "ess": [109.4, 250.0]},
    "parameters": {"rotation_rad": {"mean": 0.000232231, "sd": 4.1462e-07, "q05": 0.00023159, "q95": 0.00023291,
                                    "informed": True, "fixed": False},
                   "alignment_rad:profile_seed": {"mean": 0.0, "sd": 0.0, "q05": 0.0, "q95": 0.0, "fixed": True},
                   "crank_play_arcmin:lost_motion_seed": {"mean": 0.1512, "sd": 0.09214, "q05": 0.0132, "q95": 0.3301,
                                                          "informed": False, "fixed": False}},
    "notes": ["Lost motion alone measures the whole dead band.", "A second note."],
}

#: name -> text of every case, in the golden file's order.
CASES = {
    "format_evaluate(EVALUATE)": lambda: text.format_evaluate(EVALUATE),
    "format_evaluate(INTERFERING)": lambda: text.format_evaluate(INTERFERING),
    "format_tolerance(TOLERANCE)": lambda: text.format_tolerance(TOLERANCE),
    "format_tolerance(QUASI)": lambda: text.format_tolerance(QUASI),
    "format_allocation(ALLOCATION, REQUIREMENTS)": lambda: text.format_allocation(ALLOCATION, REQUIREMENTS),
    "format_allocation(INFEASIBLE, REQUIREMENTS)": lambda: text.format_allocation(INFEASIBLE, REQUIREMENTS),
    "format_binding(UNBOUND, REQUIREMENTS)": lambda: text.format_binding(UNBOUND, REQUIREMENTS),
    "format_fit(FIT, 'reports/seed/fit/fit.json')": lambda: text.format_fit(FIT, "reports/seed/fit/fit.json"),
    "format_simulated('data/p.csv')": lambda: text.format_simulated("data/p.csv"),
}


def _render() -> str:
    return "".join(f"=== {name}\n{make()}\n" for name, make in CASES.items())


def test_text_summaries_match_the_golden_file():
    rendered = _render()
    if os.environ.get("TOPOMOD_UPDATE_GOLDEN") == "1":
        GOLDEN.write_text(rendered, encoding="utf-8", newline="\n")
        pytest.skip(f"golden file {GOLDEN.name} rewritten (TOPOMOD_UPDATE_GOLDEN=1)")
    expected = GOLDEN.read_text(encoding="utf-8")
    if rendered != expected:
        diff = "".join(difflib.unified_diff(expected.splitlines(True), rendered.splitlines(True),
                                            fromfile=f"golden {GOLDEN.name}", tofile="study/report/text.py"))
        pytest.fail(f"text summaries differ from the golden file (see the module docstring to update):\n{diff}",
                    pytrace=False)


def test_the_format_functions_are_pure():
    """The same record gives the same text twice, and formatting leaves the record as it was."""
    import copy

    records = copy.deepcopy((EVALUATE, TOLERANCE, ALLOCATION, FIT))
    assert _render() == _render()
    assert (EVALUATE, TOLERANCE, ALLOCATION, FIT) == records


def test_golden_lines_hold_the_records_numbers():
    """A few lines read back by hand, so that the golden file is not just whatever the code printed."""
    lines = _render().splitlines()
    assert "  teeth in contact  14 (pins 3..16)" in lines
    assert "    3    27.000  null     61.20" in lines  # a null is not padded to its column (as before the move)
    assert "  INTERFERENCE: the disc does not fit (negative dead band); no load results" in lines
    assert "  WARNING: an iterative solver did not converge" in lines
    assert "  teeth_in_contact min 5 (clockwise sense): p = 0.02148  [0.01204, 0.03806]" in lines
    assert ("study seed: 1024 samples (1000 requested, rounded up to a power of two) x 8 crank phases (qmc, "
            "consistent clearance), interval wilson 95%") in lines
    assert "  max_contact_force_N             2031     706.5         -      1914      4033" in lines  # 2+26, 10 each
    assert any(line.startswith("  as-ground modification: 4096 posterior rows of reports/seed/fit/fit.json (sha256 "
                               "0123456789ab.., status converged): rotation_rad 0.00023223 (sd 4.15e-07)")
               for line in lines)
    assert "    as-ground modification          0.862  [  0.390,   1.785]        -  [-10.185,   7.651]" in lines
    assert ("  verification FAILED; binding requirement: backlash_arcmin (violated at the nominal design, every "
            "error at its centre: backlash_arcmin = 3.041 > 2.8; teeth_in_contact = null (interference) < 5)") in lines
    assert "none (no requirement is active at the optimum)" in lines
    assert not any("alignment_rad" in line for line in lines)  # a fixed parameter is not listed
    assert any(line.startswith("  crank_play_arcmin:lost_motion_seed") and line.endswith("NO (prior)")
               for line in lines)
    assert "  results: reports/seed/fit/fit.json" in lines
