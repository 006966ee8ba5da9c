"""The tolerance study, sample / evaluate / analyze: errors from uniform draws (errors, the tolerance model that
topomod.study.studyfile.tolerances builds from the study's tables; montecarlo), chunked evaluation on executors,
the streaming reduction, Sobol indices and intervals (sensitivity), the run (propagation) and the allocation."""
