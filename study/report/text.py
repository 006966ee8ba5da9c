"""The command line's text summaries: each a pure function of a result record (a dict), returning the text.

``topomod evaluate`` prints :func:`format_evaluate` of the nominal record (topomod.study.nominal.records.summary),
``tolerance`` :func:`format_tolerance` of ``ToleranceResult.summary``, ``allocate`` :func:`format_allocation` of
``AllocationResult.to_dict()``, ``fit`` :func:`format_fit` of the fit record (fit.json) and ``simulate``
:func:`format_simulated`.  Nothing is computed, read or printed here; the golden tests
(tests/study/report/test_text.py) pin the text of small hand-made records.  ``--json`` prints the records
themselves.  No heavy imports: the CLI imports this module before any model.
"""

from __future__ import annotations

import math

__all__ = ["format_evaluate", "format_interval", "format_sobol", "format_tolerance", "format_binding",
           "format_allocation", "format_fit", "format_simulated"]


def _or_null(v, spec: str) -> str:
    return "null" if v is None else format(v, spec)


def format_evaluate(s: dict) -> str:
    """Human-readable summary of ``evaluate``: the nominal record ``s`` at one crank phase."""
    fmt = _or_null
    lines = [f"study {s['study']}: clearance model {s['clearance_model']}, Hertz {s['hertz']}, "
             f"approach {s['approach']}, K1 = {s['K1']:.6f}, crank phase {s['phase_deg']:g} deg",
             f"  free angle per side (right, left)  {fmt(s['free_angle_per_side_arcmin'], '.4f')}'  "
             f"{fmt(s['free_angle_left_arcmin'], '.4f')}'",
             f"  dead band / backlash / lost motion  {fmt(s['dead_band_arcmin'], '.4f')}'  "
             f"{fmt(s['backlash_arcmin'], '.4f')}'  {fmt(s['lost_motion_arcmin'], '.4f')}'"]
    if s["interference"]:
        lines.append("  INTERFERENCE: the disc does not fit (negative dead band); no load results")
    else:
        lines += [f"  teeth in contact  {s['teeth_in_contact']} (pins {s['first_pin']}..{s['last_pin']})",
                  f"  F_max (at r'_c) {s['max_contact_force_N']:.2f} N, max pin force {s['max_pin_force_N']:.2f} N, "
                  f"max deformation {s['max_deformation_um']:.3f} um, max stress {s['max_contact_stress_MPa']:.1f} MPa",
                  f"  torsional stiffness (50-100 % rated) {fmt(s['torsional_stiffness_Nm_per_arcmin'], '.1f')} "
                  f"N*m/arcmin, "
                  f"in the lost-motion band {fmt(s['band_stiffness_Nm_per_arcmin'], '.1f')} N*m/arcmin (output side, "
                  f"mesh only)",
                  f"  transmission error (peak-to-peak over {s['transmission_error_period_deg']:g} deg of crank, "
                  f"{s['transmission_error_phases']} phases) loaded {fmt(s['transmission_error_arcsec'], '.4f')}\", "
                  f"kinematic {fmt(s['kinematic_transmission_error_arcsec'], '.4f')}\" "
                  f"(at {s['kinematic_disc_torque_Nm']:.3g} N*m on one disc)"]
    lines.append("  pin  phi[deg]  clearance[um]  force[N]")
    forces = s["contact_forces_N"] or [None] * len(s["pins"])
    for pin, phi, clr, force in zip(s["pins"], s["pin_angles_deg"], s["clearance_um"], forces):
        lines.append(f"  {pin:3d}  {phi:8.3f}  {fmt(clr, '13.4f')}  {fmt(force, '8.2f')}")
    if not s["converged"]:
        lines.append("  WARNING: an iterative solver did not converge")
    return "\n".join(lines)


def format_interval(record: dict) -> str:
    """The interval of a probability record (``{"interval": [low, high], ...}``), e.g. '[0.00927, 0.03307]'."""
    low, high = record["interval"]
    return f"[{low:.5f}, {high:.5f}]"


def format_sobol(sobol: dict, rows: int) -> str:
    """The Sobol table of ``tolerance``: per output and group the total and first order with their intervals."""
    cell = lambda v: f"{v:7.3f}" if v is not None else f"{'-':>7}"
    pair = lambda lo, hi: f"[{cell(lo)}, {cell(hi)}]"
    lines = [f"  Sobol indices ({rows} rows, 95 % bootstrap intervals; first order is noise where its interval "
             f"holds 0)", f"  {'output / group':32s}{'total':>7}  {'interval':18s}  {'first':>7}  interval"]
    for output, groups in sobol.items():
        lines.append(f"  {output}")
        for group, v in groups.items():
            lines.append(f"    {group:30s}{cell(v['total_order'])}  {pair(v['total_low'], v['total_high'])}  "
                         f"{cell(v['first_order'])}  {pair(v['first_low'], v['first_high'])}")
    return "\n".join(lines)


def format_tolerance(s: dict) -> str:
    """Human-readable summary of ``tolerance``: the summary record ``s`` of a tolerance run."""
    rounded = (f" ({s['samples_requested']} requested, rounded up to a power of two)"
               if s["method"] == "qmc" and s["samples"] != s["samples_requested"] else "")
    lines = [f"study {s['study']}: {s['samples']} samples{rounded} x {s['phases']} crank phases ({s['method']}, "
             f"{s['clearance_model']} clearance{', two discs' if s.get('discs', 1) == 2 else ''}), "
             f"interval {s['interval']}",
             f"  interference  p = {s['interference']['p']:.5f}  {format_interval(s['interference'])}"]
    for name, r in s["requirements"].items():
        sense = f" ({r['torque_sense']} sense)" if r.get("torque_sense") else ""
        lines.append(f"  {name} {r['sense']} {r['limit']:g}{sense}: p = {r['p']:.5f}  {format_interval(r)}")
    lines.append(f"  any requirement: p = {s['any_violation']['p']:.5f}  {format_interval(s['any_violation'])}")
    if (a := s.get("as_ground")) is not None:
        posterior = ", ".join(f"{n} {p['mean']:.5g} (sd {p['sd']:.3g})" for n, p in a["parameters"].items())
        lines.append(f"  as-ground modification: {a['posterior_rows']} posterior rows of {a['path']} (sha256 "
                     f"{a['sha256'][:12]}.., status {a['status']}): {posterior}"
                     + (f"; its share of each output's spread is the group '{a['group']}' of the Sobol table"
                        if "sobol" in s else ""))
    width = max(26, *(len(name) + 1 for name in s["outputs"]))
    lines.append(f"  {'output':{width + 4}s}mean        sd       p01       p50       p99")
    for name, o in s["outputs"].items():
        cells = "".join(f"{o[k]:10.4g}" if o.get(k) is not None else f"{'-':>10}" for k in
                        ("mean", "sd", "p01", "p50", "p99"))
        lines.append(f"  {name:{width}s}{cells}")
    if "sobol" in s:
        lines.append(format_sobol(s["sobol"], s["sobol_samples"]))
    return "\n".join(lines)


def _number(value) -> str:
    return "null (interference)" if value is None or not math.isfinite(value) else f"{value:.4g}"


def format_binding(record: dict, requirements: dict) -> str:
    """The binding requirement of an allocation record and why, e.g. 'backlash_arcmin (violated at the nominal
    design, every error at its centre: backlash_arcmin = 3.04 > 2.8)'.  ``requirements``: output -> {"sense":
    'max' or 'min', "limit": number} of the study's requirements."""
    name, reason = record["binding"], record["binding_reason"]
    if name is None:
        return f"none ({reason})"
    if reason == "violated at the nominal design":
        shown = [f"{n} = {_number(record['nominal'][n])} {'>' if requirements[n]['sense'] == 'max' else '<'} "
                 f"{requirements[n]['limit']:g}" for n in record["violated_at_nominal"]]
        return f"{name} (violated at the nominal design, every error at its centre: {'; '.join(shown)})"
    others = [n for n in record["active"] if n != name]
    return f"{name} ({reason}{'; also active: ' + ', '.join(others) if others else ''})"


def format_allocation(record: dict, requirements: dict) -> str:
    """Human-readable summary of ``allocate``: the allocation record and the study's ``requirements`` (as
    :func:`format_binding` takes them)."""
    lines = [f"allocation ({record['optimiser']}, {record['evaluations']} evaluations of {record['samples']} "
             f"samples): cost {record['cost_before']:.4g} -> {record['cost_after']:.4g}, "
             f"{'feasible' if record['feasible'] else 'INFEASIBLE'}"]
    for t in record["tolerances"]:
        lines.append(f"  {t['name']:24s} {t['stated']:8.4g} -> {t['allocated']:8.4g} {t['unit']} (x{t['scale']:.3f})")
    for r in record["requirements"]:
        lines.append(f"  {r['output']:24s} target {r['target']:.4g}: fresh {record['verify_samples']} samples "
                     f"p = {r['verified']:.5f} (upper95 {r['verified_upper95']:.5f})")
    lines.append(f"  verification {'passed' if record['passed'] else 'FAILED'}; binding requirement: "
                 f"{format_binding(record, requirements)}")
    return "\n".join(lines)


def format_fit(record: dict, results: str) -> str:
    """Human-readable summary of ``fit``: the fit record (fit.json) and where it was written (``results``)."""
    d = record["diagnostics"]
    lines = [f"fit of {record['study']} to {', '.join(x['path'] for x in record['data'])}: status {d['status']}, "
             f"{d['n_steps']} steps x {d['n_walkers']} walkers, acceptance {d['acceptance']:.2f}, "
             f"tau_max {max(d['tau']):.1f}, ESS min {min(d['ess']):.0f}",
             "  parameter                                   mean          sd         q05         q95   informed"]
    for name, p in record["parameters"].items():
        if p.get("fixed"):
            continue
        lines.append(f"  {name:40s}{p['mean']:12.5g}{p['sd']:12.4g}{p['q05']:12.5g}{p['q95']:12.5g}   "
                     f"{'yes' if p.get('informed') else 'NO (prior)'}")
    lines += [f"  note: {note}" for note in record["notes"]]
    lines.append(f"  results: {results}")
    return "\n".join(lines)


def format_simulated(path) -> str:
    """What ``simulate`` says when it has written its file."""
    return f"wrote {path}"
