"""Topomod: the cycloid-pin stage of RV reducers with topological tooth-profile modification.

One import namespace over the checkout's top-level folders (setuptools ``package-dir``):
``topomod.model`` (model/, the pure forward model), ``topomod.inference`` (inference/, the
identification of the as-ground modification) and ``topomod.study`` (study/, study files, the
tolerance study, the report and the command line).  ``python -m topomod`` is the ``topomod`` command.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("topomod")
except _metadata.PackageNotFoundError:  # imported from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
