"""The study's edge of the identification: a validated study turned, once, into what topomod.inference takes.

:func:`design_of` gives the model objects (:class:`topomod.inference.options.Design`), :func:`fit_source` the
study's name and the digests of its tables that a fit records in its fingerprint, and :func:`fit_study` fits the
study's modification to data files with :func:`topomod.inference.fit.fit_data`.  The inference package itself
never reads a study.

The table digests keep the meaning they had when the fit read the study (``--modification-from`` compares them,
:mod:`topomod.study.studyfile.asground`): one per table of the study document after the ``--set`` overrides, in
the document's order, each ``topomod.files.table_digest`` of its canonical JSON; the text-only tables
(:data:`TEXT_TABLES`) left out and [inference] without the keys that steer a run (:data:`RUN_KEYS`).
"""

from __future__ import annotations

from topomod.files import table_digest
from topomod.inference.options import Design, FitSource

__all__ = ["RUN_KEYS", "TEXT_TABLES", "design_of", "fit_source", "fit_study"]

#: [inference] keys that steer a run without defining its posterior: walkers and seed (the checkpoint checks them
#: on their own), steps (what --resume extends), map_starts (only the start point) and data (fingerprinted by
#: content, not by path).
RUN_KEYS = ("walkers", "steps", "seed", "map_starts", "data")
#: Study tables that are text only (title, description): no number of the fit depends on them.
TEXT_TABLES = ("study",)


def design_of(study) -> Design:
    """The model objects of a study (topomod.study.studyfile.schema.Study): gear, material, nominal modification,
    load case and model variants."""
    return Design(gear=study.gear, material=study.material, modification=study.modification, load=study.load,
                  stage=study.options)


def fit_source(study) -> FitSource:
    """The study's name and the digest of each of its tables as a fit's fingerprint holds them (module
    docstring)."""
    tables = {}
    for table, value in study.document.items():
        if table in TEXT_TABLES:
            continue
        if table == "inference" and isinstance(value, dict):
            value = {k: v for k, v in value.items() if k not in RUN_KEYS}
        tables[table] = table_digest(value)
    return FitSource(name=study.name, tables=tables)


def fit_study(study, data_paths, **options):
    """:func:`topomod.inference.fit.fit_data` of the study's design, [inference] settings and source; ``options``
    are its keywords (kind, walkers, steps, seed, out_dir, resume, progress, map_starts).  Returns its
    :class:`topomod.inference.fit.FitOutcome`."""
    from topomod.inference.fit import fit_data  # emcee, h5py and the model: when a fit is made

    return fit_data(design_of(study), data_paths, study.inference, source=fit_source(study), **options)
