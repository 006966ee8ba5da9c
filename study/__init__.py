"""Study definitions (TOML), tolerance propagation, allocation, the CLI and the report builder."""
