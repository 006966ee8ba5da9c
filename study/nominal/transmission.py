"""The transmission error of a study: the JSON keys of the nominal design and the report's series and spectra of
the nominal design and a few designs with sampled errors (issue 12, items 1 and 3).

Kinematic: at ``[options] kinematic_load`` x the rated output torque x the disc share on one disc (1 % by default);
loaded: at T_c (``[load] disc_torque_Nm``).  The nominal design repeats every mesh period, so it is sampled over
one (:data:`topomod.model.transmission.PHASES_PER_MESH` phases); the sampled designs over the period their errors
need (one output turn with the seed's per-pin and per-tooth tolerances).  Units at the edge: arcsec, deg, N*m.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pandas is imported where a table is built: `topomod evaluate` needs no table (0.3 s)
    import pandas as pd

from topomod import streams
from topomod.files import finite
from topomod.model.transmission import PHASES_PER_MESH, main_orders, transmission_error
from topomod.model.units import ARCSEC_PER_RAD, DEG_PER_RAD, NM_PER_NMM

__all__ = ["SAMPLED_DESIGNS", "light_disc_torque", "study_transmission_error", "transmission_summary",
           "sampled_errors", "transmission_records"]

#: Designs with sampled errors in the report's transmission-error figures, full and fast report (the exact path over
#: a whole output turn costs ~2 s per design at 4 phases per mesh period on an idle core).
SAMPLED_DESIGNS = {False: 4, True: 2}
#: Phases per mesh period of the sampled designs (a whole output turn: 1560 mesh periods for the seed), full and
#: fast report; the peak-to-peak moves by < 0.2 arcsec from 4 to 8 for the seed's tolerances (exact path).
SAMPLED_PER_MESH = {False: 8, True: 4}


def light_disc_torque(study) -> float:
    """Disc torque of the kinematic transmission error: kinematic_load x rated output torque x disc share [N*mm]."""
    return study.options.kinematic_load * study.load.rated_output_torque * study.load.disc_share


def study_transmission_error(study, *, deviations=None, modification=None, per_mesh=PHASES_PER_MESH,
                             clearance_model=None):
    """Transmission error of the study's design (or ``modification``) with ``deviations``, kinematic and loaded
    (torque axis 0 and 1), the study's model variants (``clearance_model`` overrides the study's)."""
    opts = study.options
    return transmission_error(study.gear, study.material,
                              study.modification if modification is None else modification,
                              torques=(light_disc_torque(study), study.load.disc_torque), deviations=deviations,
                              per_mesh=per_mesh, clearance_model=clearance_model or opts.clearance_model,
                              hertz=opts.hertz, approach=opts.approach)


def transmission_summary(study, te=None) -> dict:
    """The JSON keys of the nominal design's transmission error: peak-to-peak of the loaded and the kinematic one
    (the worse of the two senses), the amplitudes of the main orders per output turn (loaded, clockwise and
    counterclockwise), the period sampled and its phase count."""
    te = study_transmission_error(study) if te is None else te
    ptp = te.peak_to_peak * ARCSEC_PER_RAD  # (torque, sense)
    orders = main_orders(study.gear)
    amplitudes = te.amplitudes(orders)[1] * ARCSEC_PER_RAD  # loaded, (sense, order)
    nan = bool(te.interference)
    return {
        "transmission_error_arcsec": None if nan else finite(np.max(ptp[1])),
        "kinematic_transmission_error_arcsec": None if nan else finite(np.max(ptp[0])),
        "transmission_error_orders": [int(m) for m in orders],
        "transmission_error_order_amplitudes_arcsec": None if nan else
        [[finite(a) for a in amplitudes[:, k]] for k in range(len(orders))],
        "transmission_error_period_deg": float(te.period_angle * DEG_PER_RAD),
        "transmission_error_phases": int(te.phase.size),
        "kinematic_disc_torque_Nm": float(light_disc_torque(study) * NM_PER_NMM),
    }


def sampled_errors(study, count: int, seed: int):
    """``count`` draws of the study's tolerances from the named stream ``transmission_designs``: (Deviations,
    as-ground Modification), or None without [tolerances]."""
    tol = study.tolerances
    if tol is None:
        return None
    u = streams.generator(seed, "transmission_designs").random((count, tol.dimension))
    deviations, as_ground, _ = tol.errors(u, study)  # the crank-bearing clearance is a constant series term
    return deviations, as_ground


def _series_rows(design: str, te, index=()) -> pd.DataFrame:
    import pandas as pd
    err = te.error[index] * ARCSEC_PER_RAD  # (torque, sense, K)
    return pd.DataFrame({"design": design, "psi_deg": te.phase * DEG_PER_RAD,
                         "output_angle_deg": te.phase * DEG_PER_RAD / te.teeth,
                         "kinematic_cw_arcsec": err[0, 0], "kinematic_ccw_arcsec": err[0, 1],
                         "loaded_cw_arcsec": err[1, 0], "loaded_ccw_arcsec": err[1, 1]})


def _spectrum_rows(design: str, te, index=()) -> pd.DataFrame:
    import pandas as pd
    err = te.error[index]
    spectrum = 2.0 * np.abs(np.fft.rfft(err, axis=-1)) / err.shape[-1] * ARCSEC_PER_RAD
    k = np.arange(1, (err.shape[-1] + 1) // 2)  # below the Nyquist bin (order_amplitudes' convention)
    return pd.DataFrame({"design": design, "order": k * te.order,
                         "kinematic_cw_arcsec": spectrum[0, 0, k], "kinematic_ccw_arcsec": spectrum[0, 1, k],
                         "loaded_cw_arcsec": spectrum[1, 0, k], "loaded_ccw_arcsec": spectrum[1, 1, k]})


def transmission_records(study, *, fast: bool, seed: int | None = None, stage=None) -> dict:
    """The report's records: ``transmission`` (the series of every design over its period), ``transmission_spectrum``
    (amplitude per order per output turn) and ``transmission_meta`` (period, phases, designs, clearance models).

    The sampled designs draw the study's tolerances from their own stream (seed: ``seed`` or [monte_carlo] seed)
    with the study's clearance model, as the nominal design (the `consistent` relief steps make jumps in the series
    where a displaced pin crosses a segment limit); ``stage.update()`` once per design."""
    import pandas as pd
    nominal = study_transmission_error(study)
    series, spectra = [_series_rows("nominal", nominal)], [_spectrum_rows("nominal", nominal)]
    if stage is not None:
        stage.update()
    meta = {"nominal": {"period": nominal.period, "period_deg": float(nominal.period_angle * DEG_PER_RAD),
                        "phases": int(nominal.phase.size), "clearance_model": study.options.clearance_model},
            "sampled": None, "kinematic_disc_torque_Nm": float(light_disc_torque(study) * NM_PER_NMM),
            "loaded_disc_torque_Nm": float(study.load.disc_torque * NM_PER_NMM)}
    count = SAMPLED_DESIGNS[fast]
    drawn = sampled_errors(study, count, study.monte_carlo.seed if seed is None else seed)
    if drawn is not None:
        model = study.options.clearance_model
        te = study_transmission_error(study, deviations=drawn[0], modification=drawn[1],
                                      per_mesh=SAMPLED_PER_MESH[fast], clearance_model=model)
        for j in range(count):
            series.append(_series_rows(f"sample {j + 1}", te, (j,)))
            spectra.append(_spectrum_rows(f"sample {j + 1}", te, (j,)))
            if stage is not None:
                stage.update()
        ptp = te.peak_to_peak * ARCSEC_PER_RAD
        meta["sampled"] = {"count": count, "period": te.period,
                           "period_deg": float(te.period_angle * DEG_PER_RAD), "phases": int(te.phase.size),
                           "per_mesh": SAMPLED_PER_MESH[fast], "clearance_model": model,
                           "loaded_arcsec": [[finite(v) for v in row] for row in ptp[:, 1]],
                           "kinematic_arcsec": [[finite(v) for v in row] for row in ptp[:, 0]],
                           "orders": [int(m) for m in main_orders(study.gear)],
                           "order_amplitudes_arcsec": [[finite(v) for v in row]
                                                       for row in te.amplitudes(main_orders(study.gear))[:, 1, 0]
                                                       * ARCSEC_PER_RAD],
                           "interference": [bool(x) for x in te.interference]}
    return {"transmission": pd.concat(series, ignore_index=True),
            "transmission_spectrum": pd.concat(spectra, ignore_index=True), "transmission_meta": meta}
