"""Records of one design: the nominal evaluation and its tables (records), the seed paper against this model
(seed_paper), the transmission error (transmission) and the two discs of the unit (reducer)."""
