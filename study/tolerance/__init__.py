"""The tolerance study, sample / evaluate / analyze: errors from uniform draws (montecarlo, with the tolerance
tables of topomod.study.studyfile.tolerances), chunked evaluation on executors, the streaming reduction, Sobol
indices and intervals (sensitivity), the run (propagation) and the allocation."""
