"""The study-file language: TOML -> a validated Study (schema), the tables of tolerances and requirements."""
