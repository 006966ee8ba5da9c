"""Study files and what is done with them: ``studyfile`` (TOML -> validated Study), ``nominal`` (records of
one design), ``tolerance`` (errors from draws, Monte Carlo, reduction, sensitivity, allocation, executors),
``report`` (number formats, sections, renderers, figures, manifest); ``run`` is the pipeline of
``topomod run`` and ``cli`` the command line."""
